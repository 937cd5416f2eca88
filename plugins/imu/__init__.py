"""The IMU plugin (imu.md): one measurement model for simulation and fit, the effects catalogue,
``imu-dataset/1`` data sets, the 24-parameter calibration with uncertainties, Allan deviation, the
diagnosis, the Ferraris-session importer.

Provides the simulated IMU ``imu/sim_imu`` (:mod:`.device`, sampling :mod:`.source`), the step type
``imu_positions``, the analyses ``imu_calibration``, ``imu_diagnosis``, ``imu_allan`` and ``imu_acceptance`` (residuals
after a calibration and noise density, with measurements a procedure puts limits on: :mod:`.acceptance`; nominal
section ``nominal.imu``),
the handlers of ``metrostand calibrate`` and ``metrostand diagnose`` for ``imu-dataset/1`` data and of
``calibrate``, ``diagnose`` and ``export`` for run logs of stands with a device of kind ``imu``
(``runlog:imu``), and the command ``metrostand imu``. Heavy modules load on use.
"""
from __future__ import annotations

from typing import Any

from metrostand.hooks import Analysis, Command, DataHandler, DeviceKind, NominalSection, StepType, UncertaintyModel, hookimpl

from .names import BUDGET_QUANTITIES, DATASET_FORMAT, RUNLOG_FORMAT


def _make_sim_imu(settings: dict[str, Any], ctx: Any) -> Any:
    from .device import make_sim_imu

    return make_sim_imu(settings, ctx)


def _positions(body: dict[str, Any], ctx: Any) -> Any:
    from .steps import imu_positions

    return imu_positions(body, ctx)


def _calibration(points: list[Any], ctx: Any) -> dict[str, Any]:
    from .runlog import calibration_analysis

    return calibration_analysis(points, ctx)


def _diagnosis(points: list[Any], ctx: Any) -> dict[str, Any]:
    from .runlog import diagnosis_analysis

    return diagnosis_analysis(points, ctx)


def _allan(points: list[Any], ctx: Any) -> dict[str, Any]:
    from .runlog import allan_analysis

    return allan_analysis(points, ctx)


def _acceptance(points: list[Any], ctx: Any) -> dict[str, Any]:
    from .acceptance import run

    return run(points, ctx)


def _check_acceptance(ctx: Any) -> None:
    from .acceptance import check_unit

    check_unit(ctx)


def _summarize_acceptance(doc: dict[str, Any]) -> list[str]:
    from .acceptance import summarize

    return summarize(doc)


def _summarize(doc: dict[str, Any]) -> list[str]:
    from .runlog import summarize

    return summarize(doc)


@hookimpl
def metrostand_device_kinds() -> list[DeviceKind]:
    from .device import SETTINGS_SCHEMA

    return [DeviceKind("imu", "sim_imu", _make_sim_imu, SETTINGS_SCHEMA,
                       "simulated IMU (accelerometer and gyro triads, imu.md model, noise, hidden effects) on a turntable",
                       simulated=True, role="sensor")]


@hookimpl
def metrostand_step_types() -> list[StepType]:
    from .steps import POSITIONS_SCHEMA

    return [StepType("imu_positions", POSITIONS_SCHEMA, _positions,
                     "static IMU positions (faces6, positions24) reached with the three axes, each settled then recorded")]


@hookimpl
def metrostand_analyses() -> list[Analysis]:
    from .acceptance import MEASUREMENTS
    from .runlog import NOMINAL_SCHEMA

    nominal = NominalSection("imu", NOMINAL_SCHEMA)
    return [Analysis("imu_calibration", "calibrator", _calibration, "the 24 base parameters of an IMU (imu.md), with σ",
                     _summarize, nominal),
            Analysis("imu_diagnosis", "diagnoser", _diagnosis, "what the IMU base model misses (effects catalogue)",
                     _summarize, nominal),
            Analysis("imu_allan", "noise", _allan, "Allan deviation of a static IMU record (IEEE 952 N, B, K)", _summarize,
                     nominal),
            Analysis("imu_acceptance", "acceptance", _acceptance, "a calibrated IMU's residual biases, scale factors and "
                     "misalignments after its calibration, and noise density", _summarize_acceptance, nominal, MEASUREMENTS,
                     check=_check_acceptance)]


@hookimpl
def metrostand_data_handlers() -> list[DataHandler]:
    from .commands import DATA_HANDLERS

    return DATA_HANDLERS


@hookimpl
def metrostand_commands() -> list[Command]:
    from .commands import COMMANDS

    return COMMANDS


def _load_budget(path: str, warn: Any, reader: Any = None) -> Any:
    from .budget import load

    return load(path, warn, reader)


def _measurand_keys(budget: dict[str, Any]) -> list[str]:
    from .budget import measurand_keys

    return measurand_keys(budget)


@hookimpl
def metrostand_uncertainty_models() -> list[UncertaintyModel]:
    return [UncertaintyModel(fmt, _load_budget, BUDGET_QUANTITIES, "the 24 base parameters of imu-calibration/1",
                             takes_reader=True, measurand_keys=_measurand_keys) for fmt in (DATASET_FORMAT, RUNLOG_FORMAT)]
