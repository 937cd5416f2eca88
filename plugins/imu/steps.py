"""``imu_positions: {set: faces6 | positions24, samples, settle_s, test_every, stage, sensor}``.

One static point per orientation of the set (:func:`.simulate.cube_positions`: the 24 orientations of a
cube with its faces along the table's axes, or one per face up), reached with the three axes (angles wrapped
into [-180, 180) deg), then ``settle_s`` s of rest and a capture of ``samples`` samples. Points are tagged
``segment: imu_static``.
"""
from __future__ import annotations

from typing import Any, Iterator

from metrostand.messages import Msg
from metrostand.steps import EXPR, INT, NUM, num, obj, wrap_deg

SETS = {"faces6": 6, "positions24": 24}
POSITIONS_SCHEMA = obj({"set": {"anyOf": [{"enum": list(SETS)}, EXPR]}, "samples": INT, "settle_s": NUM, "test_every": INT,
                        "stage": {"type": "string"}, "sensor": {"type": "string"}}, ("set", "samples"))


def positions(name: str) -> list[dict[str, float]]:
    """The set's table targets {outer, middle, inner} (deg)."""
    from .simulate import cube_positions

    return [{"outer": wrap_deg(a), "middle": wrap_deg(b), "inner": wrap_deg(c)} for a, b, c in cube_positions(SETS[name])]


def imu_positions(body: dict[str, Any], ctx: Any) -> Iterator[Msg]:
    """The set's points through core's ``track`` step (its point: move, settle, capture)."""
    samples = num(ctx, body["samples"], "samples", int)
    settle = num(ctx, body.get("settle_s", 0.0), "settle_s")
    name = ctx.eval(body["set"])
    if name not in SETS:
        raise ctx.error(f"set: expected one of {', '.join(SETS)}, got {name!r}")
    if samples < 1 or settle < 0:
        raise ctx.error(f"samples must be at least 1 and settle_s not negative, got {samples} and {settle}")
    track = {"points": positions(name), "frames": samples, "settle_s": settle,
             **{k: body[k] for k in ("test_every", "stage", "sensor") if k in body}}
    saved, ctx.tags = ctx.tags, {**ctx.tags, "segment": "imu_static"}
    yield from ctx.registry.step_type("track").compile(track, ctx)
    ctx.tags = saved
