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

N defaults to floor(T / frame period); more does not fit between A and B. The frames' points carry the tag
``sweep: "<axis> <signed rate> deg/s"`` (their ``index`` counts on among the points of the FOV; the line is the
point's ``step_path``). ``sweep_angle`` replaces the point's angles (core's capture reads them at the capture's
start: the run log keeps that read) by the stage's angles latched at the frame's exposure mid-time
t_s + exposure/2 (``t_s``: the reading's exposure start on the stand clock), logged as a ``position_at`` read.
"""
from __future__ import annotations

import math
from typing import Any, Iterator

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
    setting (``axes`` or ``limits``) and the safety block's; the default of :class:`AxisLimits` when none is given."""
    settings = spec.devices[stage].get("settings") or {}
    given = [((settings.get(k) or {}).get(axis) or {}).get("max_accel_deg_s2") for k in ("axes", "limits")]
    given.append(spec.safety_limits(stage).get(axis, {}).get("max_accel_deg_s2"))
    given = [float(v) for v in given if v is not None]
    return min(given) if given else AxisLimits().max_accel_deg_s2


def frame_period(spec: Any, sensor: str) -> float:
    """The sensor's exposure time (s) from the stand file (``exposure_s``), frames back to back (the plan's period)."""
    return float((spec.devices[sensor].get("settings") or {}).get("exposure_s", DEFAULT_FRAME_PERIOD_S))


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
    rate = math.copysign(speed, b - a)
    accel, period = axis_accel(ctx.stand, stage, axis), frame_period(ctx.stand, sensor)
    seconds = abs(b - a) / speed
    fit = math.floor(seconds / period + 1e-9)
    frames = num(ctx, body.get("frames", fit), "frames", int)
    test_every = num(ctx, body.get("test_every", 0), "test_every", int)
    if not 1 <= frames <= fit:
        raise ctx.error(f"frames: {frames} frames of {period:g} s do not fit the {seconds:g} s from {a:g} to {b:g} deg at "
                        f"{speed:g} deg/s (at most {fit}): lower the rate, lengthen the line or give fewer frames")
    label = f"{axis} {rate:+g} deg/s"
    yield ctx.msg("sweep", stage=stage, sensor=sensor, axis=axis, from_deg=a, to_deg=b, rate_deg_s=rate, frames=frames,
                  accel_deg_s2=accel, frame_period_s=period)
    yield ctx.msg("move", stage, targets={**ctx.station, **at, axis: a - rate * rate / (2.0 * accel) * math.copysign(1.0, rate)})
    yield ctx.msg("rate_start", stage, rates={axis: rate})
    spacing = seconds / frames
    for k in range(frames):
        if k and spacing - period > 1e-9:
            yield ctx.msg("sleep", seconds=spacing - period)
        seq, tags = ctx.new_point(test_every)
        ctx.point = seq
        yield ctx.msg("point_begin", tags={**tags, "sweep": label})
        yield ctx.msg("capture", sensor, frames=1)
        yield ctx.msg("sweep_angle", stage, exposure_s=period)
        yield ctx.msg("point_end")
        ctx.point = None
    yield ctx.msg("rate_hold", stage, seconds=seconds)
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
