"""Checks and estimates on a compiled message stream, before anything moves (``--dry-run`` and every run).

Every ``move`` target is checked against the stage's effective soft limits (its own narrowed by the
stand's ``safety`` block); the duration is estimated with :class:`AxisKinematics` move times (the
slowest axis of each move, plus its settle), ``sleep`` s and ``frames`` x the sensor's ``frame_period_s`` (or ``exposure_s``).

Rate segments (``rate_start`` .. ``rate_stop``) are followed through time: each rate is checked against
the axis' ``max_rate_deg_s``, the stage for the :class:`~metrostand.devices.RateStage` capability, and the angles the axis passes through —
ramp up, constant rate while the segment's other messages take their time, ramp down — against its
position limits, unless the stand's ``safety`` block declares the axis ``continuous``. A rate segment
needs a known start angle (a ``move`` before it) on a limited axis. Ramps are at the axis' effective
``max_accel_deg_s2`` (a device configured above the stand's safety acceleration is refused before the plan:
:func:`metrostand.stand.check_safety_rates`).
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import Any, Collection, Mapping

from .devices import AxisLimits, RateStage
from .errors import UserError
from .kinematics import AxisKinematics, ramp_distance
from .messages import CORE_COMMANDS, Msg

DEFAULT_FRAME_PERIOD_S = 0.1


@dataclass
class Violation:
    """A message the stand may not execute. ``text`` says what is wrong for checks other than a move target;
    ``at`` is ``FILE:LINE:COL: `` of the step in the procedure file (when its marks are known)."""

    msg: Msg
    axis: str
    target_deg: float
    limits: AxisLimits | None
    text: str = ""
    at: str = ""

    def __str__(self) -> str:
        dev = self.msg.device
        if self.text:
            what = self.text
        elif self.limits is None:
            what = f"stage {dev!r} has no axis {self.axis!r}"
        elif not self.limits.finite():
            what = (f"stage {dev!r} axis {self.axis} has soft limits [{self.limits.min_deg:g}, {self.limits.max_deg:g}] deg "
                    f"that are not finite numbers, so no target can be checked: fix the limits (the stand file's or the device's own)")
        elif not math.isfinite(self.target_deg):
            what = f"stage {dev!r} axis {self.axis} target {self.target_deg:g} deg is not a finite number"
        else:
            what = (f"stage {dev!r} axis {self.axis} target {self.target_deg:g} deg outside the soft "
                    f"limits [{self.limits.min_deg:g}, {self.limits.max_deg:g}] deg")
        return f"{self.at}{self.msg.where()}: {what}"


def by_step(violations: list[Violation]) -> list[tuple[Violation, int]]:
    """The first violation of each step (file order) and how many like it the step has: out-of-limit targets
    count together, other checks (rates, rate segments) each by their own text."""
    first: dict[tuple[str, str], list] = {}
    for v in violations:
        first.setdefault((v.msg.step_path, v.text), [v, 0])[1] += 1
    return [(v, n) for v, n in first.values()]


class LimitViolation(UserError, ValueError):
    """Targets outside the soft limits; nothing has been sent to any device.

    Reported once per step: where the step is in the procedure file (when the plan had its marks), its
    first bad target (axis, value, limits) and how many more the step has.
    """

    def __init__(self, violations: list[Violation]):
        self.violations = violations
        super().__init__(self.lines()[0])

    def lines(self) -> list[str]:
        out = []
        for v, n in by_step(self.violations):
            more = f" (and {n - 1} more of this step)" if n > 1 else ""
            out.append(f"{v}{more} — nothing moved: change the step or its parameters (--set), "
                       "or the stand's safety limits")
        return out

    def __str__(self) -> str:
        return "\n".join(self.lines())


@dataclass
class StepSummary:
    moves: int = 0
    points: int = 0
    ranges: dict[str, list[float]] = field(default_factory=dict)
    rates: dict[str, list[float]] = field(default_factory=dict)  # axis -> [min, max] commanded rate (deg/s)
    rate_s: float = 0.0  # time spent in rate segments (s)

    def extend(self, axis: str, lo: float, hi: float) -> None:
        r = self.ranges.setdefault(axis, [lo, hi])
        r[0], r[1] = min(r[0], lo), max(r[1], hi)


@dataclass
class Plan:
    messages: list[Msg]
    points: int
    duration_s: float
    violations: list[Violation]
    steps: dict[str, StepSummary]

    def describe(self) -> str:
        lines = [f"{'step':<48} {'moves':>6} {'points':>6}  axis ranges (deg)"]
        for path, s in self.steps.items():
            rng = ", ".join(f"{a} {_span(lo, hi)}" for a, (lo, hi) in s.ranges.items())
            if s.rates:
                rates = ", ".join(f"{a} {_span(lo, hi)}" for a, (lo, hi) in s.rates.items())
                rng += f"{'; ' if rng else ''}rate {rates} deg/s for {s.rate_s:.1f} s"
            lines.append(f"{path:<48} {s.moves:>6} {s.points:>6}  {rng}")
        h, rem = divmod(self.duration_s, 3600)
        lines.append(f"{self.points} points, estimated duration {int(h)} h {rem / 60:.1f} min ({self.duration_s:.0f} s) "
                     "of time on the real stand (moves, settling, exposures; a simulated stand runs in seconds)")
        if self.violations:
            steps = by_step(self.violations)
            lines.append(f"REJECTED: {len(self.violations)} violation(s) of the stand's limits in {len(steps)} step(s); "
                         "nothing moved (one line per step follows on stderr)")
        return "\n".join(lines)


def _span(lo: float, hi: float) -> str:
    """``lo..hi`` (or ``lo`` alone) of the table, to 1e-6 of a degree or deg/s: an angle computed as 0 may come
    out as -5.8e-16, which the table should show as 0."""
    a, b = (f"{round(v, 6) + 0.0:g}" for v in (lo, hi))
    return a if a == b else f"{a}..{b}"


def kinematics_of(stage: Any, limits: Mapping[str, AxisLimits]) -> dict[str, AxisKinematics]:
    """The stage's own kinematics if it exposes them (simulated stages), else ones built from its limits."""
    own = getattr(stage, "kinematics", None) if stage is not None else None
    if own:
        return {a: AxisKinematics(min(k.max_rate_deg_s, limits[a].max_rate_deg_s) if a in limits else k.max_rate_deg_s,
                                  k.max_accel_deg_s2, k.settle_s) for a, k in own.items()}
    return {a: AxisKinematics(lim.max_rate_deg_s, lim.max_accel_deg_s2, 0.0) for a, lim in limits.items()}


_LABEL_PART = re.compile(r"([^.\[\]]+)((?:\[[^\]]*\])*)")


def label_path(step_path: str) -> tuple:
    """JSON path of a message's step label: ``steps[1].loop[n=1].steps[0].grid`` -> ``("steps", 1, "loop", "steps", 0, "grid")``."""
    out: list[Any] = []
    for name, brackets in _LABEL_PART.findall(step_path):
        out.append(name)
        out += [int(b) for b in re.findall(r"\[(\d+)\]", brackets)]
    return tuple(out)


@dataclass
class _Spin:
    """An axis in a rate segment, as the plan follows it: rate (deg/s), angle (deg, None if unknown), the span it covered."""

    start: Msg
    rate: float
    accel: float
    angle: float | None
    lo: float | None = None
    hi: float | None = None
    held: float = 0.0  # time at the commanded rate since it was reached (s)
    t_start: float = 0.0  # the plan's time at the segment's start (s)

    def go(self, distance: float) -> None:
        if self.angle is None:
            return
        self.angle += distance
        self.lo = self.angle if self.lo is None else min(self.lo, self.angle)
        self.hi = self.angle if self.hi is None else max(self.hi, self.angle)


@dataclass
class PlanCheck:
    """What a plugin's message command sees in the plan (``MessageCommand.plan(msg, check) -> seconds``): the
    stages' effective ``limits``, the built ``stages`` and ``sensors`` (empty in a dry run of a hardware stand),
    the axes' last planned ``positions`` {stage: {axis: deg}}, and ``refuse(msg, text)`` to reject a message
    before anything moves."""

    limits: Mapping[str, Mapping[str, AxisLimits]]
    stages: Mapping[str, Any]
    sensors: Mapping[str, Any]
    positions: Mapping[str, Mapping[str, float]]
    refuse: Any


def make_plan(messages: list[Msg], limits: Mapping[str, Mapping[str, AxisLimits]], *, stages: Mapping[str, Any] | None = None,
              sensors: Mapping[str, Any] | None = None, marks: Any = None, commands: Mapping[str, Any] | None = None,
              axes_unknown: Collection[str] = ()) -> Plan:
    """Check and estimate ``messages``. ``limits``: stage name -> axis -> effective limits; ``marks``: the
    procedure file's (then each violation names its file, line and column); ``commands``: the plugins'
    message commands (:class:`~metrostand.hooks.MessageCommand`), each estimated and checked by its ``plan``;
    a command neither core nor a plugin knows is refused.

    ``axes_unknown``: stages whose axes are not known (a stand file that declares no limits of its own, only
    a safety block): their axes without limits are not checked, rather than called missing.
    """
    stages, sensors, commands = stages or {}, sensors or {}, commands or {}
    kin = {name: kinematics_of(stages.get(name), lim) for name, lim in limits.items()}
    pos: dict[str, dict[str, float]] = {}  # start unknown (reading it would be a device command): first move free
    spins: dict[str, dict[str, _Spin]] = {}  # stage -> axis -> its rate segment in progress
    violations: list[Violation] = []
    steps: dict[str, StepSummary] = {}
    duration, points = 0.0, 0

    def refuse(m: Msg, axis: str, text: str = "", target: float = 0.0, lim: AxisLimits | None = None) -> None:
        at = ""
        if marks is not None:
            line, col = marks.at(label_path(m.step_path), key=True)
            at = f"{marks.file}:{line}:{col}: "
        violations.append(Violation(m, axis, target, lim, text, at))

    def elapse(dt: float) -> None:
        """``dt`` seconds pass: every spinning axis turns on."""
        for axes in spins.values():
            for sp in axes.values():
                sp.go(sp.rate * dt)
                sp.held += dt

    def end_spin(dev: str, axis: str, sp: _Spin) -> None:
        """The axis is at rest again: check the angles it passed through, note where it is."""
        lim = limits.get(dev, {}).get(axis)
        s = steps.setdefault(sp.start.step_path, StepSummary())
        s.rate_s = max(s.rate_s, duration - sp.t_start)
        if sp.angle is not None:
            pos.setdefault(dev, {})[axis] = sp.angle
            s.extend(axis, sp.lo, sp.hi)
        if lim is not None and not lim.continuous and sp.lo is not None and not (lim.contains(sp.lo) and lim.contains(sp.hi)):
            far = sp.hi if lim.contains(sp.lo) else sp.lo
            refuse(sp.start, axis, f"stage {dev!r} axis {axis} would turn to {far:g} deg during the rate segment (ramps "
                                   f"included), outside the soft limits [{lim.min_deg:g}, {lim.max_deg:g}] deg — shorten "
                                   f"the segment (duration_s, angle_deg), start it elsewhere, or declare the axis continuous "
                                   f"in the stand's safety block if it has slip rings", far, lim)

    for m in messages:
        cmd = m.command
        if cmd == "move":
            lim, here, k = limits.get(m.device, {}), pos.setdefault(m.device, {}), kin.get(m.device, {})
            s = steps.setdefault(m.step_path, StepSummary())
            s.moves += 1
            longest = 0.0
            for axis, target in m.args["targets"].items():
                al = lim.get(axis)
                if (al is None and m.device not in axes_unknown) or (al is not None and not al.contains(target)):
                    refuse(m, axis, target=target, lim=al)
                if axis in spins.get(m.device, {}):
                    refuse(m, axis, f"stage {m.device!r} axis {axis} is in a rate segment — stop it before a move")
                s.extend(axis, target, target)
                ax = k.get(axis)
                if ax is not None:
                    d = abs(target - here.get(axis, target))
                    if d > 0:
                        longest = max(longest, ax.move_time(d) + ax.settle_s)
                here[axis] = target
            elapse(longest)
            duration += longest
        elif cmd == "rate_start":
            duration += _start_spins(m, limits.get(m.device, {}), stages.get(m.device),
                                     pos.get(m.device, {}), spins.setdefault(m.device, {}), steps, refuse, duration)
        elif cmd == "rate_hold":
            held = min((sp.held for sp in spins.get(m.device, {}).values()), default=0.0)
            dt = max(0.0, m.args["seconds"] - held)
            elapse(dt)
            duration += dt
        elif cmd == "rate_stop":
            axes = spins.get(m.device, {})
            longest, stopped = 0.0, []
            for axis in m.args["axes"]:
                sp = axes.pop(axis, None)
                if sp is None:
                    continue
                sp.go(ramp_distance(sp.rate, 0.0, sp.accel))
                settle = kin.get(m.device, {}).get(axis)
                longest = max(longest, abs(sp.rate) / sp.accel + (settle.settle_s if settle is not None else 0.0))
                stopped.append((axis, sp))
            elapse(longest)
            duration += longest
            for axis, sp in stopped:
                end_spin(m.device, axis, sp)
        elif cmd == "sleep":
            elapse(m.args["seconds"])
            duration += m.args["seconds"]
        elif cmd == "capture":
            sensor = sensors.get(m.device)
            period = getattr(sensor, "frame_period_s", None) or getattr(sensor, "exposure_s", DEFAULT_FRAME_PERIOD_S)
            elapse(m.args["frames"] * period)
            duration += m.args["frames"] * period
        elif cmd == "point_begin":
            points += 1
            steps.setdefault(m.step_path, StepSummary()).points += 1
        elif cmd in commands:
            own = commands[cmd].plan
            dt = own(m, PlanCheck(limits, stages, sensors, pos, lambda msg, text: refuse(msg, "", text))) if own else 0.0
            elapse(dt)
            duration += dt
        elif cmd not in CORE_COMMANDS:
            refuse(m, "", f"no installed plugin handles the message command {cmd!r}")
    for dev, axes in spins.items():  # the teardown stops what is still spinning
        for axis, sp in axes.items():
            sp.go(ramp_distance(sp.rate, 0.0, sp.accel))
            end_spin(dev, axis, sp)
    return Plan(messages, points, duration, violations, steps)


def _start_spins(m: Msg, lim: Mapping[str, AxisLimits], stage: Any, here: Mapping[str, float],
                 spinning: dict[str, _Spin], steps: dict[str, StepSummary], refuse: Any, now: float) -> float:
    """Check a ``rate_start`` and begin following its axes; returns its duration (the longest ramp, s)."""
    s = steps.setdefault(m.step_path, StepSummary())
    dev = m.device
    if stage is not None and not isinstance(stage, RateStage):
        refuse(m, "", f"stage {dev!r} cannot run at a commanded rate (its device has no rate mode, "
                      f"metrostand.devices.RateStage) — use a rate table for this step")
        return 0.0
    longest = 0.0
    ramps: list[tuple[_Spin, float]] = []
    for axis, rate in m.args["rates"].items():
        al = lim.get(axis)
        if al is None:
            refuse(m, axis, f"stage {dev!r} has no axis {axis!r}")
            continue
        if stage is not None and axis not in stage.rate_axes:
            refuse(m, axis, f"stage {dev!r} axis {axis} has no rate mode (its rate axes: {', '.join(stage.rate_axes) or 'none'}) "
                            f"— spin one of those")
        if not abs(rate) <= al.max_rate_deg_s:  # also a NaN rate or limit
            side, bound = ("below", -al.max_rate_deg_s) if rate < 0 else ("above", al.max_rate_deg_s)
            refuse(m, axis, f"stage {dev!r} axis {axis} rate {rate:g} deg/s {side} the limit of {bound:g} deg/s "
                            f"— lower the rate's magnitude", lim=al)
        # the device ramps at its own acceleration: the effective limit (the stand refuses a device configured above its
        # safety block's, metrostand.stand.check_safety_rates)
        accel = al.max_accel_deg_s2
        prev = spinning.get(axis)
        angle = prev.angle if prev is not None else here.get(axis)
        if angle is None and not al.continuous:
            refuse(m, axis, f"stage {dev!r} axis {axis}: its angle before the rate segment is unknown, so the segment cannot "
                            f"be checked against the position limits — move the axis first (or declare it continuous in the "
                            f"stand's safety block)")
        v0 = prev.rate if prev is not None else 0.0
        sp = prev if prev is not None else _Spin(m, 0.0, accel, angle, angle, angle, t_start=now)
        if prev is not None and v0 * rate < 0:  # through rest: the turning point is the far end of the ramp
            sp.go(ramp_distance(v0, 0.0, accel))
            sp.go(ramp_distance(0.0, rate, accel))
        else:
            sp.go(ramp_distance(v0, rate, accel))
        sp.rate, sp.accel, sp.held = float(rate), accel, 0.0
        ramps.append((sp, abs(rate - v0) / accel))
        r = s.rates.setdefault(axis, [rate, rate])
        r[0], r[1] = min(r[0], rate), max(r[1], rate)
        spinning[axis] = sp
        longest = max(longest, ramps[-1][1])
    # the hold begins once the slowest ramp ends: until then the other axes turn at their (new) rates
    for sp, t in ramps:
        sp.go(sp.rate * (longest - t))
    for sp in spinning.values():
        if all(sp is not q for q, _ in ramps):
            sp.go(sp.rate * longest)
    return longest
