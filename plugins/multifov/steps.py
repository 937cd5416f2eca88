"""The multi-FOV plugin's procedure steps ``select_fov`` (its message command ``fov``) and ``sweep`` (:mod:`.sweep`).

``select_fov: {fov: 2}`` moves the stage to the FOV's station (the angles that put a zenith star on
its nominal boresight), centres later point patterns there and tags later points with ``fov: 2``;
it emits the plugin's ``fov`` message command, whose handler logs the selection (re-run on resume,
since it sets what the points after it are).
"""
from __future__ import annotations

from typing import Any, Iterator

from metrostand.hooks import MessageCommand, StepType
from metrostand.messages import Msg
from metrostand.steps import INT, num, obj, wrap_deg

from . import nominal
from .sweep import MESSAGE_COMMANDS as SWEEP_COMMANDS
from .sweep import STEP_TYPES as SWEEP_STEPS


def fov_station(nominal_fov: dict[str, Any]) -> dict[str, float]:
    """Stage angles (deg) that put a zenith star on the boresight of a FOV of nominal yaw/pitch.

    Under the nominal chain (outer x, middle y, inner z; docs/conventions.md §2–4) the star is on
    the boresight at inner = -yaw, outer = -pitch, middle = 0.
    """
    return {"outer": float(-nominal_fov["pitch_deg"]), "middle": 0.0, "inner": wrap_deg(-float(nominal_fov["yaw_deg"]))}


def _select_fov(body: dict[str, Any], ctx: Any) -> Iterator[Msg]:
    fov = num(ctx, body["fov"], "fov", int)
    try:
        station = fov_station(nominal.fov_entry(ctx.stand.nominal(nominal.KEY), fov))
    except LookupError as exc:
        raise ctx.error(str(exc)) from None
    ctx.tags, ctx.station = {**ctx.tags, "fov": fov}, station
    yield ctx.msg("fov", fov=fov)
    yield ctx.msg("move", ctx.device("stage", body.get("stage")), targets=dict(station))


def _log_fov(runner: Any, m: Msg) -> None:
    runner.event("fov", fov=m.args["fov"], step_path=m.step_path)


STEP_TYPES = [StepType("select_fov", obj({"fov": INT, "stage": {"type": "string"}}, ("fov",)), _select_fov,
                       "move to a FOV's station and tag subsequent points with its id"), *SWEEP_STEPS]
MESSAGE_COMMANDS = [MessageCommand("fov", _log_fov, plan=lambda m, check: 0.0, on_resume="run",
                                   description="subsequent points are taken in FOV args.fov (logged as an event)"),
                    *SWEEP_COMMANDS]
