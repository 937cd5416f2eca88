"""Core's built-in procedure step types, registered through ``metrostand_step_types`` like any plugin's.

Angles are degrees, times seconds. A *point* (grid, track) is: ``point_begin``, ``move`` to the
point, its ``do`` steps (default: ``settle`` for ``settle_s`` then ``capture`` of ``frames``),
``point_end``; its tags are the compile context's (plugins' steps set them) plus ``index`` and
``role``. A grid's default centre is the context's ``station`` (a plugin's step sets it too).
The helpers ``num`` and ``obj`` are for plugins' step types as well.
A ``rate`` segment (rates in deg/s) is ``rate_start`` (ramp up), its captures, ``rate_hold`` until the
axes have run ``duration_s`` at their rates, ``rate_stop`` (ramp down to rest); with a capture (or
``do`` steps) it is one point.
"""
from __future__ import annotations

import math
from typing import Any, Iterator

from .hooks import ReplayFactory, StepType, hookimpl
from .messages import Msg
from .procedure import CompileContext, CompileError
from .validation import schema_problems

# A grid beyond a million points (weeks on a stand at a second a point) is a typo in its width or step,
# and expanding it would only exhaust memory.
MAX_GRID_POINTS = 1_000_000

EXPR = {"type": "string", "pattern": r"^\s*\$\{.*\}\s*$"}
NUM = {"anyOf": [{"type": "number"}, EXPR]}
INT = {"anyOf": [{"type": "integer"}, EXPR]}
BOOL = {"anyOf": [{"type": "boolean"}, EXPR]}
LEVEL = {"anyOf": [{"type": "number", "minimum": 0, "maximum": 1}, EXPR]}  # a light source's relative output (LightSource)
STEPS = {"type": "array", "items": {"type": "object", "minProperties": 1, "maxProperties": 1}, "x-steps": True}
ANGLES = {"type": "object", "additionalProperties": NUM}
FRAMES = {"anyOf": [{"type": "integer", "minimum": 1}, EXPR]}  # expressions: checked by num(..., low=) when compiled
SECONDS = {"anyOf": [{"type": "number", "minimum": 0}, EXPR]}
EVERY = {"anyOf": [{"type": "integer", "minimum": 0}, EXPR]}
CAPTURE = {"type": "object", "properties": {"sensor": {"type": "string"}, "frames": FRAMES}, "additionalProperties": False}
_POINT_PROPS = {"stage": {"type": "string"}, "sensor": {"type": "string"}, "frames": FRAMES, "settle_s": SECONDS,
                "test_every": EVERY, "do": STEPS}


def obj(props: dict[str, Any], required: tuple[str, ...] = ()) -> dict[str, Any]:
    return {"type": "object", "properties": props, "required": list(required), "additionalProperties": False}


def wrap_deg(angle: float) -> float:
    """Angle folded into [-180, 180) deg."""
    return (angle + 180.0) % 360.0 - 180.0


def num(ctx: CompileContext, value: Any, what: str, kind: type = float, low: float | None = None) -> Any:
    """``value`` evaluated: a finite number (``kind`` int: an integer), at least ``low`` if given."""
    v = ctx.eval(value)
    want = ("an integer" if kind is int else "a finite number") + ("" if low is None else f" >= {low:g}")
    if (isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or (kind is int and v != int(v))
            or (low is not None and v < low)):
        raise ctx.error(f"{what}: expected {want}, got {v!r}")
    return kind(v)


def _angles(ctx: CompileContext, values: dict[str, Any]) -> dict[str, float]:
    return {axis: num(ctx, v, axis) for axis, v in values.items()}


def _points(targets: Iterator[dict[str, float]], body: dict[str, Any], ctx: CompileContext) -> Iterator[Msg]:
    stage = ctx.device("stage", body.get("stage"))
    test_every = num(ctx, body.get("test_every", 0), "test_every", int, low=0)
    do = body.get("do")
    if do is None:
        sensor = ctx.device("sensor", body.get("sensor"))
        frames = num(ctx, body.get("frames", 1), "frames", int, low=1)
        settle = num(ctx, body.get("settle_s", 0.0), "settle_s", low=0)
    for target in targets:
        seq, tags = ctx.new_point(test_every)
        ctx.point = seq
        yield ctx.msg("point_begin", tags=tags)
        yield ctx.msg("move", stage, targets=target)
        if do is None:
            if settle > 0:
                yield ctx.msg("sleep", seconds=settle)
            yield ctx.msg("capture", sensor, frames=frames)
        else:
            yield from ctx.compile_steps(do, ("do",))
        yield ctx.msg("point_end")
        ctx.point = None


def _move(body: dict[str, Any], ctx: CompileContext) -> Iterator[Msg]:
    stage = ctx.device("stage", body.get("stage"))
    yield ctx.msg("move", stage, targets=_angles(ctx, {k: v for k, v in body.items() if k != "stage"}))


def _grid(body: dict[str, Any], ctx: CompileContext) -> Iterator[Msg]:
    a0, a1 = body.get("axes", ["outer", "middle"])
    centre = {**ctx.station, **_angles(ctx, body.get("centre", {}))}
    if a0 not in centre or a1 not in centre:
        raise ctx.error(f"grid needs a centre for axes {a0} and {a1} (give 'centre', or a step that sets a station first)")
    half, step = num(ctx, body["half_width_deg"], "half_width_deg"), num(ctx, body["step_deg"], "step_deg")
    if step <= 0 or half < 0:
        raise ctx.error(f"grid needs step_deg > 0 and half_width_deg >= 0, got {step} and {half}")
    n = round(half / step)
    if (2 * n + 1) ** 2 > MAX_GRID_POINTS:
        raise ctx.error(f"a grid of half width {half:g} deg in steps of {step:g} deg has {(2 * n + 1) ** 2:.3g} points, "
                        f"more than {MAX_GRID_POINTS:g}: check half_width_deg and step_deg")
    offsets = [k * step for k in range(-n, n + 1)]

    def zigzag() -> Iterator[dict[str, float]]:
        for row, d0 in enumerate(offsets):
            for d1 in (offsets if row % 2 == 0 else offsets[::-1]):
                yield {**centre, a0: round(centre[a0] + d0, 9), a1: round(centre[a1] + d1, 9)}

    yield from _points(zigzag(), body, ctx)


def _track(body: dict[str, Any], ctx: CompileContext) -> Iterator[Msg]:
    pts = ctx.eval(body["points"])
    yield from _points(({**ctx.station, **_angles(ctx, p)} for p in pts), body, ctx)


def _settle(body: dict[str, Any], ctx: CompileContext) -> Iterator[Msg]:
    yield ctx.msg("sleep", seconds=num(ctx, body["seconds"], "seconds", low=0))


def _capture(body: dict[str, Any], ctx: CompileContext) -> Iterator[Msg]:
    yield ctx.msg("capture", ctx.device("sensor", body.get("sensor")), frames=num(ctx, body.get("frames", 1), "frames", int, low=1))


def _rate(body: dict[str, Any], ctx: CompileContext) -> Iterator[Msg]:
    stage = ctx.device("stage", body.get("stage"))
    rates = {axis: num(ctx, v, f"axes.{axis}") for axis, v in body["axes"].items()}
    if ("duration_s" in body) == ("angle_deg" in body):
        raise ctx.error("a rate segment needs exactly one of duration_s (s at the constant rate) or angle_deg "
                        "(deg the fastest axis turns at its constant rate)")
    fastest = max(abs(r) for r in rates.values())
    if "duration_s" in body:
        seconds = num(ctx, body["duration_s"], "duration_s")
    elif fastest == 0.0:
        raise ctx.error("angle_deg needs a rate other than 0 on some axis")
    else:
        seconds = abs(num(ctx, body["angle_deg"], "angle_deg")) / fastest
    settle = num(ctx, body.get("settle_s", 0.0), "settle_s")
    if seconds < 0 or settle < 0:
        raise ctx.error(f"duration_s and settle_s must not be negative, got {seconds} and {settle}")
    point = "capture" in body or "do" in body
    if point:
        seq, tags = ctx.new_point(0)
        ctx.point = seq
        yield ctx.msg("point_begin", tags={**tags, "rates_deg_s": rates, "rate_s": seconds})
    yield ctx.msg("rate_start", stage, rates=rates)
    if settle > 0:
        yield ctx.msg("sleep", seconds=settle)
    if "capture" in body:
        yield from ctx.registry.step_type("capture").compile(body["capture"], ctx)
    if "do" in body:
        yield from ctx.compile_steps(body["do"], ("do",))
    yield ctx.msg("rate_hold", stage, seconds=seconds)
    yield ctx.msg("rate_stop", stage, axes=list(rates))
    if point:
        yield ctx.msg("point_end")
        ctx.point = None


def _light(body: dict[str, Any], ctx: CompileContext) -> Iterator[Msg]:
    args = {}
    if "on" in body:
        on = ctx.eval(body["on"])
        if not isinstance(on, bool):
            raise ctx.error(f"on: expected true or false, got {on!r}")
        args["on"] = on
    if "level" in body:
        args["level"] = num(ctx, body["level"], "level")
        if not 0.0 <= args["level"] <= 1.0:
            raise ctx.error(f"level: expected a relative output in 0..1 (metrostand.devices.LightSource), got {args['level']:g}")
    yield Msg("light", ctx.device("light", body.get("source")), args, ctx.label, ctx.point)


def _loop(body: dict[str, Any], ctx: CompileContext) -> Iterator[Msg]:
    over = body["over"]
    over = ctx.names[over] if isinstance(over, str) and over in ctx.names else ctx.eval(over)
    if not isinstance(over, list):
        raise ctx.error(f"over: expected a list or the name of a list parameter, got {over!r}")
    var = body.get("as", "item")
    saved = ctx.names.get(var, ctx)
    for value in over:
        ctx.names[var] = value
        yield from ctx.compile_steps(body["steps"], ("steps",), f"[{var}={value}]")
    if saved is ctx:
        ctx.names.pop(var, None)
    else:
        ctx.names[var] = saved


def _checkpoint(body: dict[str, Any], ctx: CompileContext) -> Iterator[Msg]:
    yield ctx.msg("checkpoint", label=ctx.eval(body.get("label", "")))


def _args_problems(args: Any, schema: dict[str, Any]) -> list[tuple[tuple, str]]:
    """``args`` of an analysis step against its analysis' ``args_schema``: (path within the step, problem) each; a
    value still an expression (``${...}``: evaluated when the procedure compiles) passes."""
    def at(path: tuple) -> Any:
        value = args
        for key in path:
            try:
                value = value[key]
            except (KeyError, IndexError, TypeError):
                return None
        return value

    return [(("args",) + path, message) for path, message, _ in schema_problems(args, schema)
            if not (isinstance(at(path), str) and "${" in at(path))]


def _analysis_check(body: dict[str, Any], registry: Any) -> list[tuple[tuple, str]]:
    """The analysis named is installed and the step's args are what it takes (checked when the procedure loads, so
    compiling can rely on the name)."""
    from .registry import PluginError

    try:
        analysis = registry.analysis(body["name"])
    except PluginError as exc:
        return [(("name",), str(exc))]
    return _args_problems(body.get("args", {}), analysis.args_schema)


def _analysis(body: dict[str, Any], ctx: CompileContext) -> Iterator[Msg]:
    args = ctx.eval(body.get("args", {}))
    for path, message in _args_problems(args, ctx.registry.analysis(body["name"]).args_schema)[:1]:
        raise CompileError(ctx.path + path, message)
    yield ctx.msg("analysis", name=body["name"], json=ctx.eval(body.get("json")), args=args)


def _report(body: dict[str, Any], ctx: CompileContext) -> Iterator[Msg]:
    yield ctx.msg("report", path=ctx.eval(body.get("path")), title=ctx.eval(body.get("title", "")))


BUILTIN_STEPS = [
    StepType("move", {**ANGLES, "properties": {"stage": {"type": "string"}}, "minProperties": 1}, _move,
             "move a stage's axes to absolute angles (deg): {stage?, outer, middle, inner}"),
    StepType("grid", obj({**_POINT_PROPS, "axes": {"type": "array", "items": {"type": "string"}, "minItems": 2, "maxItems": 2},
                           "centre": ANGLES, "half_width_deg": NUM, "step_deg": NUM}, ("half_width_deg", "step_deg")),
             _grid, "zig-zag square grid of points over two axes (default outer, middle) around centre (default: the station)"),
    StepType("track", obj({**_POINT_PROPS, "points": {"anyOf": [{"type": "array", "items": ANGLES}, EXPR]}}, ("points",)),
             _track, "a list of points {axis: deg}"),
    StepType("settle", obj({"seconds": SECONDS}, ("seconds",)), _settle, "wait on the stand clock (s)"),
    StepType("capture", CAPTURE, _capture, "capture n frames"),
    StepType("rate", obj({"stage": {"type": "string"}, "axes": {**ANGLES, "minProperties": 1}, "duration_s": NUM, "angle_deg": NUM,
                           "settle_s": NUM, "capture": CAPTURE, "do": STEPS}, ("axes",)), _rate,
             "rate segment: spin axes at constant rates {axis: deg/s} for duration_s (or angle_deg of the fastest axis) "
             "at the rate, capturing during it (capture, do), then ramp down to rest"),
    StepType("light", obj({"source": {"type": "string"}, "on": BOOL, "level": LEVEL}), _light, "light source on/off and level 0..1"),
    StepType("loop", obj({"over": {"anyOf": [{"type": "array"}, {"type": "string"}]}, "as": {"type": "string"}, "steps": STEPS},
                          ("over", "steps")), _loop, "repeat steps over a list (or a list parameter), binding 'as'"),
    StepType("checkpoint", obj({"label": {"type": "string"}}), _checkpoint,
             "flush the run log and mark a resumable boundary"),
    StepType("analysis", obj({"name": {"type": "string"}, "json": {"type": "string"}, "args": {"type": "object"}}, ("name",)),
             _analysis, "run a registered Analysis on the points so far; json: write its result there", check=_analysis_check),
    StepType("report", obj({"path": {"type": "string"}, "title": {"type": "string"}}), _report,
             "print (and write to path) a summary of the run and its analyses"),
]


@hookimpl
def metrostand_step_types() -> list[StepType]:
    return list(BUILTIN_STEPS)


def _replay_device(cls: str) -> Any:
    def make(settings: dict[str, Any], ctx: Any, tape: Any) -> Any:
        from . import replay

        return getattr(replay, cls)(ctx.name, tape)
    return make


@hookimpl
def metrostand_replay_factories() -> list[ReplayFactory]:
    """Replay devices of the built-in roles, answering from the recorded exchanges."""
    return [ReplayFactory(_replay_device("ReplayStage"), role="stage", description="recorded moves, rates and positions"),
            ReplayFactory(_replay_device("ReplayLight"), role="light", description="recorded settings and states"),
            ReplayFactory(_replay_device("ReplaySensor"), role="sensor", description="recorded readings, described as recorded")]
