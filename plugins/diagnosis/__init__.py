"""Discrepancy diagnosis of multi-FOV calibration data (issue 5): ``metrostand diagnose``, the
``multifov_diagnosis`` analysis, residual-structure tests, model selection over the effects catalogue,
observability of the effects the track cannot see, report plots."""
from __future__ import annotations

from typing import Any

from metrostand.hooks import Analysis, Command, hookimpl


def _configure(p: Any) -> None:
    from .commands import configure as conf

    conf(p)


def _run(args: Any) -> int:
    from .commands import run

    return run(args)


def _analysis(points: list[Any], ctx: Any) -> dict[str, Any]:
    from .commands import analysis

    return analysis(points, ctx)


@hookimpl
def metrostand_commands() -> list[Command]:
    return [Command("diagnose", "name what the base model misses in a data set (multi-FOV, or any format a plugin handles), fit and score catalogue effects",
                    _configure, _run)]


@hookimpl
def metrostand_analyses() -> list[Analysis]:
    from metrostand.plugins.multifov import nominal

    return [Analysis("multifov_diagnosis", "diagnoser", _analysis,
                     "residual structure, forward selection of catalogue effects, observability (issue 5)",
                     nominal=nominal.section())]
