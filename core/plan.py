"""Checks and estimates on a compiled message stream, before anything moves (``--dry-run`` and every run).

Every ``move`` target is checked against the stage's effective soft limits (its own narrowed by the
stand's ``safety`` block); the duration is estimated with :class:`AxisKinematics` move times (the
slowest axis of each move, plus its settle), ``sleep`` s and ``frames`` x the sensor's ``frame_period_s`` (or ``exposure_s``).
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Any, Mapping

from .devices import AxisLimits
from .errors import UserError
from .kinematics import AxisKinematics
from .messages import Msg
from .validation import Marks

DEFAULT_FRAME_PERIOD_S = 0.1


@dataclass
class Violation:
    msg: Msg
    axis: str
    target_deg: float
    limits: AxisLimits | None

    def __str__(self) -> str:
        dev = self.msg.device
        if self.limits is None:
            return f"{self.msg.where()}: stage {dev!r} has no axis {self.axis!r}"
        return (f"{self.msg.where()}: stage {dev!r} axis {self.axis} target {self.target_deg:g} deg outside the soft "
                f"limits [{self.limits.min_deg:g}, {self.limits.max_deg:g}] deg")


def by_step(violations: list[Violation]) -> list[tuple[Violation, int]]:
    """The first violation of each step (file order) and how many the step has in all."""
    first: dict[str, list] = {}
    for v in violations:
        first.setdefault(v.msg.step_path, [v, 0])[1] += 1
    return [(v, n) for v, n in first.values()]


def _json_path(step_path: str) -> tuple:
    """``steps[1].loop[fov=3].steps[1].grid`` -> ``("steps", 1, "loop", "steps", 1, "grid")`` (labels dropped)."""
    bare = re.sub(r"\[[^\]]*=[^\]]*\]", "", step_path)
    return tuple(name or int(index) for name, index in re.findall(r"([A-Za-z_]\w*)|\[(\d+)\]", bare))


class LimitViolation(UserError, ValueError):
    """Targets outside the soft limits; nothing has been sent to any device.

    Reported once per step: where the step is in the procedure file (with ``marks``), its first bad
    target (axis, value, limits) and how many more the step has.
    """

    def __init__(self, violations: list[Violation], marks: Marks | None = None):
        self.violations, self.marks = violations, marks
        super().__init__(self.lines()[0])

    def lines(self) -> list[str]:
        out = []
        for v, n in by_step(self.violations):
            where = ""
            if self.marks is not None:
                line, col = self.marks.at(_json_path(v.msg.step_path), key=True)
                where = f"{self.marks.file}:{line}:{col}: "
            more = f" (and {n - 1} more targets of this step)" if n > 1 else ""
            out.append(f"{where}{v}{more} — nothing moved: change the step or its parameters (--set), "
                       "or the stand's safety limits")
        return out

    def __str__(self) -> str:
        return "\n".join(self.lines())


@dataclass
class StepSummary:
    moves: int = 0
    points: int = 0
    ranges: dict[str, list[float]] = field(default_factory=dict)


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
            rng = ", ".join(f"{a} {lo:g}..{hi:g}" if lo != hi else f"{a} {lo:g}" for a, (lo, hi) in s.ranges.items())
            lines.append(f"{path:<48} {s.moves:>6} {s.points:>6}  {rng}")
        h, rem = divmod(self.duration_s, 3600)
        lines.append(f"{self.points} points, estimated duration {int(h)} h {rem / 60:.1f} min ({self.duration_s:.0f} s) "
                     "of time on the real stand (moves, settling, exposures; a simulated stand runs in seconds)")
        if self.violations:
            steps = by_step(self.violations)
            lines.append(f"REJECTED: {len(self.violations)} targets in {len(steps)} step(s) outside the soft limits; "
                         "nothing moved (one line per step follows on stderr)")
        return "\n".join(lines)


def kinematics_of(stage: Any, limits: Mapping[str, AxisLimits]) -> dict[str, AxisKinematics]:
    """The stage's own kinematics if it exposes them (simulated stages), else ones built from its limits."""
    own = getattr(stage, "kinematics", None) if stage is not None else None
    if own:
        return {a: AxisKinematics(min(k.max_rate_deg_s, limits[a].max_rate_deg_s) if a in limits else k.max_rate_deg_s,
                                  k.max_accel_deg_s2, k.settle_s) for a, k in own.items()}
    return {a: AxisKinematics(lim.max_rate_deg_s, lim.max_accel_deg_s2, 0.0) for a, lim in limits.items()}


def make_plan(messages: list[Msg], limits: Mapping[str, Mapping[str, AxisLimits]], *, stages: Mapping[str, Any] | None = None,
              sensors: Mapping[str, Any] | None = None, all_axes_known: bool = True) -> Plan:
    """Check and estimate ``messages``. ``limits``: stage name -> axis -> effective limits.

    ``all_axes_known=False`` (limits from a stand file's safety block alone): an axis without limits
    there is not checked, rather than called missing.
    """
    stages, sensors = stages or {}, sensors or {}
    kin = {name: kinematics_of(stages.get(name), lim) for name, lim in limits.items()}
    pos: dict[str, dict[str, float]] = {}  # start unknown (reading it would be a device command): first move free
    violations: list[Violation] = []
    steps: dict[str, StepSummary] = {}
    duration, points = 0.0, 0
    for m in messages:
        cmd = m.command
        if cmd == "move":
            lim, here, k = limits.get(m.device, {}), pos.setdefault(m.device, {}), kin.get(m.device, {})
            s = steps.setdefault(m.step_path, StepSummary())
            s.moves += 1
            longest = 0.0
            for axis, target in m.args["targets"].items():
                al = lim.get(axis)
                if (al is None and all_axes_known) or (al is not None and not al.contains(target)):
                    violations.append(Violation(m, axis, target, al))
                r = s.ranges.setdefault(axis, [target, target])
                r[0], r[1] = min(r[0], target), max(r[1], target)
                ax = k.get(axis)
                if ax is not None:
                    d = abs(target - here.get(axis, target))
                    if d > 0:
                        longest = max(longest, ax.move_time(d) + ax.settle_s)
                here[axis] = target
            duration += longest
        elif cmd == "sleep":
            duration += m.args["seconds"]
        elif cmd == "capture":
            sensor = sensors.get(m.device)
            period = getattr(sensor, "frame_period_s", None) or getattr(sensor, "exposure_s", DEFAULT_FRAME_PERIOD_S)
            duration += m.args["frames"] * period
        elif cmd == "point_begin":
            points += 1
            steps.setdefault(m.step_path, StepSummary()).points += 1
    return Plan(messages, points, duration, violations, steps)
