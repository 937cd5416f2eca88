"""The multi-FOV star sensor plugin: model, data sets, calibration (docs/conventions.md).

Provides the device kind ``star_sensor/sim_multifov``, the analyses ``multifov_calibration`` (reading
the stand's ``nominal.multifov`` section, :mod:`.nominal`) and ``star_sensor_acceptance`` (a verification
track against a calibration, with measurements a procedure puts limits on, :mod:`.acceptance`), the step ``select_fov`` with its message
command ``fov`` (:mod:`.steps`), the star centroids' reading channel (:mod:`.spots`), live-view
entities and the commands ``calibrate``, ``export``, ``simulate`` and ``montecarlo``. Heavy modules
load on use.
"""
from __future__ import annotations

from typing import Any

from metrostand.hooks import Analysis, Command, DeviceKind, LiveRenderer, MessageCommand, StepType, UncertaintyModel, hookimpl

from . import nominal
from .names import BUDGET_QUANTITIES, DATASET_FORMAT, LOSSES


def _make_sensor(settings: dict[str, Any], ctx: Any) -> Any:
    from .sim_sensor import make_sensor

    return make_sensor(settings, ctx)


def _run_calibration(points: list[Any], ctx: Any) -> dict[str, Any]:
    from .analysis import run

    return run(points, ctx)


def _checked(doc: dict[str, Any], source: str) -> tuple[bool, str] | None:
    from .analysis import checked

    return checked(doc, source)


@hookimpl
def metrostand_device_kinds() -> list[DeviceKind]:
    from .sim_sensor import SETTINGS_SCHEMA

    return [DeviceKind("star_sensor", "sim_multifov", _make_sensor, SETTINGS_SCHEMA,
                       "simulated multi-FOV star sensor (shared model, hidden truth and effects, reproducible noise)",
                       simulated=True, role="sensor")]


def _run_acceptance(points: list[Any], ctx: Any) -> dict[str, Any]:
    from .acceptance import run

    return run(points, ctx)


def _check_acceptance(ctx: Any) -> None:
    from .acceptance import check_calibration

    check_calibration(ctx)


def _summarize_acceptance(doc: dict[str, Any]) -> list[str]:
    from .acceptance import summarize

    return summarize(doc)


def _summarize(doc: dict[str, Any]) -> list[str]:
    from .report import summary_markdown

    return summary_markdown(doc).splitlines()[2:]  # without the title line


@hookimpl
def metrostand_analyses() -> list[Analysis]:
    from .acceptance import MEASUREMENTS

    return [Analysis("multifov_calibration", "calibrator", _run_calibration,
                     "two-stage LM calibration of a multi-FOV star sensor (multifov-calibration/1)", _summarize,
                     nominal.section(), args_schema={"type": "object", "properties": {"loss": {"enum": list(LOSSES)}}},
                     checked=_checked),
            Analysis("star_sensor_acceptance", "acceptance", _run_acceptance,
                     "a calibrated sensor's verification track against its calibration: spot position and angular-distance "
                     "errors", _summarize_acceptance, nominal.section(), MEASUREMENTS, check=_check_acceptance)]


@hookimpl
def metrostand_step_types() -> list[StepType]:
    from .steps import STEP_TYPES

    return list(STEP_TYPES)


@hookimpl
def metrostand_message_commands() -> list[MessageCommand]:
    from .steps import MESSAGE_COMMANDS

    return list(MESSAGE_COMMANDS)


@hookimpl
def metrostand_commands() -> list[Command]:
    from . import commands

    return commands.COMMANDS


def _fov_view() -> Any:
    from .live import FovView

    return FovView()


@hookimpl
def metrostand_live_renderers() -> list[LiveRenderer]:
    return [LiveRenderer("multifov", _fov_view, "mean centroid per FOV image plane, analysis residual arrows")]


def _load_budget(path: str, warn: Any, reader: Any = None) -> Any:
    from .budget import load

    return load(path, warn, reader)


def _measurand_keys(budget: dict[str, Any]) -> list[str]:
    from .budget import measurand_keys

    return measurand_keys(budget)


@hookimpl
def metrostand_uncertainty_models() -> list[UncertaintyModel]:
    return [UncertaintyModel(DATASET_FORMAT, _load_budget, BUDGET_QUANTITIES,
                             "two-stage calibration: f, x0, y0, distortion per FOV, structure angles", takes_reader=True,
                             measurand_keys=_measurand_keys)]
