"""The multi-FOV plugin's ``sweep`` step: frames captured while one axis turns at a constant rate.

``sweep: {axis, from_deg: A, to_deg: B, rate_deg_s: R, at: {axis: deg}, stage?, frames?, test_every?}``
(angles absolute, deg; axes not in ``at`` stay at the station of ``select_fov``). Compiled to core messages:

- ``sweep`` (this plugin's command: logs the sweep; its plan check refuses a stage whose acceleration is not
  the one the back-off was computed with, a sensor whose frame period is not the compiled one, and a stage
  without :class:`~metrostand.devices.LatchingStage`),
- ``move`` to A backed off by the ramp distance R²/(2a) (a: the axis' acceleration from the stand file), so the
  axis reaches |R| (sign of B − A) exactly as it passes A,
- ``rate_start``, then N frames evenly over the T = |B − A|/|R| s from A to B (frame k starts k·T/N s after
  A; a ``sleep`` fills the gap when T/N exceeds the frame period): each frame its own point (``point_begin``,
  ``capture`` of 1 frame, ``sweep_angle``, ``point_end``), then ``rate_hold`` T s and ``rate_stop`` (ramp down).

N defaults to floor(T / frame period); more does not fit between A and B. ``test_every``: every n-th point of the
FOV (counted across lines and other steps, as a grid counts) is a test point. The frames' points carry the tag
``sweep: "<axis> <signed rate> deg/s"`` (their ``index`` counts on among the points of the FOV; the line is the
point's ``step_path``). ``sweep_angle`` replaces the point's angles (core's capture reads them at the capture's
start: the run log keeps that read) by the stage's angles latched at the frame's exposure mid-time
t_s + exposure/2 (``t_s``: the reading's exposure start on the stand clock), logged as a ``position_at`` read.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Iterator

import numpy as np

from metrostand.devices import AxisLimits, LatchingStage
from metrostand.hooks import MessageCommand, StepType
from metrostand.messages import Msg
from metrostand.plan import DEFAULT_FRAME_PERIOD_S
from metrostand.status import DeviceError
from metrostand.steps import ANGLES, INT, NUM, num, obj

AXES = ("outer", "middle", "inner")
SCHEMA = obj({"axis": {"enum": list(AXES)}, "from_deg": NUM, "to_deg": NUM, "rate_deg_s": NUM, "at": ANGLES,
              "stage": {"type": "string"}, "sensor": {"type": "string"}, "frames": INT, "test_every": INT},
             ("axis", "from_deg", "to_deg", "rate_deg_s"))


def axis_accel(spec: Any, stage: str, axis: str) -> float:
    """The acceleration (deg/s²) the stage ramps ``axis`` with, from the stand file: the lowest of the device's own
    setting (the simulated table's ``axes.<axis>``, a hardware table's ``limits.<axis>``) and the safety block's; the
    default of :class:`AxisLimits` when none is given."""
    settings = spec.devices[stage].get("settings") or {}
    blocks = [(settings.get(k) or {}).get(axis) for k in ("axes", "limits")] + [spec.safety_limits(stage).get(axis)]
    given = [float(b["max_accel_deg_s2"]) for b in blocks if isinstance(b, dict) and "max_accel_deg_s2" in b]
    return min(given) if given else AxisLimits().max_accel_deg_s2


def frame_period(spec: Any, sensor: str) -> float:
    """The sensor's exposure time (s) from the stand file (``exposure_s``), frames back to back (the plan's period)."""
    return float((spec.devices[sensor].get("settings") or {}).get("exposure_s", DEFAULT_FRAME_PERIOD_S))


@dataclass(frozen=True)
class Line:
    """One sweep line's timing: from ``from_deg`` to ``to_deg`` (deg) at ``rate_deg_s`` (signed, deg/s), ``frames``
    exposures of ``frame_period_s`` (s) spread evenly over it (the design's lab-time and information models use it too)."""

    from_deg: float
    to_deg: float
    rate_deg_s: float
    frame_period_s: float
    frames: int

    @staticmethod
    def fitting(from_deg: float, to_deg: float, speed: float, period: float) -> int:
        """The most frames of ``period`` s that fit the line at ``speed`` deg/s (the default N)."""
        return math.floor(abs(to_deg - from_deg) / speed / period + 1e-9)

    @property
    def seconds(self) -> float:
        """T: the time from A to B at the rate (s)."""
        return abs(self.to_deg - self.from_deg) / abs(self.rate_deg_s)

    @property
    def spacing_s(self) -> float:
        return self.seconds / self.frames

    def start_deg(self, accel_deg_s2: float) -> float:
        """The backed-off start: A less the ramp distance R²/(2a) along the motion (deg)."""
        return self.from_deg - math.copysign(self.rate_deg_s ** 2 / (2.0 * accel_deg_s2), self.rate_deg_s)

    def starts_s(self) -> np.ndarray:
        """Each frame's exposure start, s after the axis passed A."""
        return self.spacing_s * np.arange(self.frames)

    def mid_deg(self) -> np.ndarray:
        """Each frame's angle at its exposure mid-time (deg): A + R·(k·T/N + E/2)."""
        return self.from_deg + self.rate_deg_s * (self.starts_s() + 0.5 * self.frame_period_s)


def _sweep(body: dict[str, Any], ctx: Any) -> Iterator[Msg]:
    stage, sensor = ctx.device("stage", body.get("stage")), ctx.device("sensor", body.get("sensor"))
    axis = body["axis"]
    a, b = num(ctx, body["from_deg"], "from_deg"), num(ctx, body["to_deg"], "to_deg")
    speed = abs(num(ctx, body["rate_deg_s"], "rate_deg_s"))
    at = {k: num(ctx, v, f"at.{k}") for k, v in (body.get("at") or {}).items()}
    if axis in at:
        raise ctx.error(f"at: gives the swept axis {axis}; its angles are from_deg and to_deg")
    if speed == 0.0 or a == b:
        raise ctx.error(f"a sweep needs rate_deg_s other than 0 and from_deg other than to_deg, got {speed:g} and {a:g}..{b:g}")
    accel, period = axis_accel(ctx.stand, stage, axis), frame_period(ctx.stand, sensor)
    fit = Line.fitting(a, b, speed, period)
    frames = num(ctx, body.get("frames", fit), "frames", int)
    test_every = num(ctx, body.get("test_every", 0), "test_every", int)
    if not 1 <= frames <= fit:
        raise ctx.error(f"frames: {frames} frames of {period:g} s do not fit the {abs(b - a) / speed:g} s from {a:g} to {b:g} "
                        f"deg at {speed:g} deg/s (at most {fit}): lower the rate, lengthen the line or give fewer frames")
    line = Line(a, b, math.copysign(speed, b - a), period, frames)
    label = f"{axis} {line.rate_deg_s:+g} deg/s"
    yield ctx.msg("sweep", stage=stage, sensor=sensor, axis=axis, from_deg=a, to_deg=b, rate_deg_s=line.rate_deg_s,
                  frames=frames, accel_deg_s2=accel, frame_period_s=period)
    yield ctx.msg("move", stage, targets={**ctx.station, **at, axis: line.start_deg(accel)})
    yield ctx.msg("rate_start", stage, rates={axis: line.rate_deg_s})
    for k in range(frames):
        if k and line.spacing_s - period > 1e-9:
            yield ctx.msg("sleep", seconds=line.spacing_s - period)
        seq, tags = ctx.new_point(test_every)
        ctx.point = seq
        yield ctx.msg("point_begin", tags={**tags, "sweep": label})
        yield ctx.msg("capture", sensor, frames=1)
        yield ctx.msg("sweep_angle", stage, exposure_s=period)
        yield ctx.msg("point_end")
        ctx.point = None
    yield ctx.msg("rate_hold", stage, seconds=line.seconds)
    yield ctx.msg("rate_stop", stage, axes=[axis])


def _plan_sweep(m: Msg, check: Any) -> float:
    """Refuse, before anything moves, a sweep whose back-off or frame timing would be wrong on the built stand."""
    stage, args = check.stages.get(m.args["stage"]), m.args
    lim = check.limits.get(args["stage"], {}).get(args["axis"])
    if lim is not None and lim.max_accel_deg_s2 != args["accel_deg_s2"]:
        check.refuse(m, f"stage {args['stage']!r} axis {args['axis']} ramps at {lim.max_accel_deg_s2:g} deg/s², the sweep's "
                        f"back-off assumed {args['accel_deg_s2']:g} deg/s² from the stand file — give the axis' "
                        f"max_accel_deg_s2 in the stage's settings or the stand's safety block")
    if stage is not None and not isinstance(stage, LatchingStage):
        check.refuse(m, f"stage {args['stage']!r} cannot report its angles at a past instant (metrostand.devices.LatchingStage: "
                        f"an encoder latch on the camera's exposure strobe, or a timestamped position record) — "
                        f"a sweep needs them at each exposure's mid-time (docs/design.md, Continuous sweeps)")
    sensor = check.sensors.get(args["sensor"])
    own = (getattr(sensor, "frame_period_s", None) or getattr(sensor, "exposure_s", None)) if sensor is not None else None
    if own is not None and own != args["frame_period_s"]:
        check.refuse(m, f"sensor {args['sensor']!r} takes {own:g} s a frame, the sweep was compiled for "
                        f"{args['frame_period_s']:g} s — give its exposure_s in the stand file")
    return 0.0


def _log_sweep(runner: Any, m: Msg) -> None:
    runner.event("sweep", step_path=m.step_path, **m.args)


def _sweep_angle(runner: Any, m: Msg) -> None:
    """The point's angles: the stage's, latched at its frame's exposure mid-time (logged as a ``position_at`` read)."""
    cur, stage = runner.current, runner.stages[m.device]
    if not isinstance(stage, LatchingStage):  # the plan refuses this before anything moves on a built stand
        raise DeviceError(m.device, f"{m.where()}: this stage cannot report its angles at an exposure's mid-time")
    t_mid = float(cur.readings[-1].t_s[0]) + 0.5 * m.args["exposure_s"]
    angles = stage.position_at(t_mid)
    runner.log.write(runner.topic("stage", m.device, "state"), {"op": "position_at", "t_s": t_mid, "angles_deg": angles,
                                                                "step_path": m.step_path, "point": m.point}, runner.clock.now())
    cur.angles_deg = {**cur.angles_deg, **angles}


STEP_TYPES = [StepType("sweep", SCHEMA, _sweep, "frames while one axis turns at a constant rate from from_deg to to_deg "
                                               "(deg, deg/s), each its own point at the exposure mid-time's angles")]
MESSAGE_COMMANDS = [
    MessageCommand("sweep", _log_sweep, plan=_plan_sweep, description="a sweep begins (logged as an event; plan checks)"),
    MessageCommand("sweep_angle", _sweep_angle, plan=lambda m, check: 0.0,
                   description="the point's angles latched at its frame's exposure mid-time (LatchingStage.position_at)"),
]
