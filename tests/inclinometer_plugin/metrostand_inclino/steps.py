"""``tilt_sweep: {angles: [...], samples: n, settle_s: s}``: one point per outer-axis angle (deg)."""
from __future__ import annotations

from typing import Any, Iterator

from metrostand.messages import Msg
from metrostand.steps import INT, NUM, num, obj

SWEEP_SCHEMA = obj({"angles": {"type": "array", "items": NUM, "minItems": 1}, "samples": INT, "settle_s": NUM,
                    "test_every": INT, "stage": {"type": "string"}, "sensor": {"type": "string"}}, ("angles",))


def tilt_sweep(body: dict[str, Any], ctx: Any) -> Iterator[Msg]:
    stage, sensor = ctx.device("stage", body.get("stage")), ctx.device("sensor", body.get("sensor"))
    samples = num(ctx, body.get("samples", 10), "samples", int)
    settle = num(ctx, body.get("settle_s", 0.0), "settle_s")
    test_every = num(ctx, body.get("test_every", 0), "test_every", int)
    saved, ctx.tags = ctx.tags, {**ctx.tags, "segment": "sweep"}
    for angle in body["angles"]:
        seq, tags = ctx.new_point(test_every)
        ctx.point = seq
        yield ctx.msg("point_begin", tags=tags)
        yield ctx.msg("move", stage, targets={"outer": num(ctx, angle, "angles[]")})
        if settle > 0:
            yield ctx.msg("sleep", seconds=settle)
        yield ctx.msg("capture", sensor, frames=samples)
        yield ctx.msg("point_end")
        ctx.point = None
    ctx.tags = saved
