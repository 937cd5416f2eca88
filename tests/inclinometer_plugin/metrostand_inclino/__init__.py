"""A single-axis inclinometer on the stand's turntable: the smallest complete sensor plugin.

What a new sensor type writes (docs/adding-a-sensor-type.md), and nothing in metrostand's core:

- a device kind ``inclinometer/sim_inclino`` with its role (``sensor``: the built-in ``capture`` step
  and replay's generic sensor take it) and settings schema;
- the device: ``describe()`` (channels ``tilt`` in deg and ``temperature`` in degC) and
  ``capture(n)`` (one block of ``n`` samples at ``rate_hz``), ``snapshot``/``restore`` for resume;
- a step type ``tilt_sweep`` (points at outer-axis angles, tagged ``segment: sweep``);
- an analysis ``inclino_calibration`` with its nominal section ``nominal.inclino`` (bias, scale)
  and schema, writing the ``inclino-dataset/1`` CSV.
"""
from __future__ import annotations

from typing import Any

from metrostand.hooks import Analysis, DeviceKind, NominalSection, StepType, hookimpl

from .analysis import NOMINAL_SCHEMA, calibrate, summarize
from .device import SETTINGS_SCHEMA, make_inclinometer
from .steps import SWEEP_SCHEMA, tilt_sweep

NOMINAL = NominalSection("inclino", NOMINAL_SCHEMA)


@hookimpl
def metrostand_device_kinds() -> list[DeviceKind]:
    return [DeviceKind("inclinometer", "sim_inclino", make_inclinometer, SETTINGS_SCHEMA,
                       "simulated single-axis inclinometer on a turntable's outer axis", simulated=True, role="sensor")]


@hookimpl
def metrostand_step_types() -> list[StepType]:
    return [StepType("tilt_sweep", SWEEP_SCHEMA, tilt_sweep, "points at outer-axis angles, each a capture of samples")]


@hookimpl
def metrostand_analyses() -> list[Analysis]:
    return [Analysis("inclino_calibration", "calibrator", calibrate, "bias and scale of an inclinometer (least squares)",
                     summarize, NOMINAL)]


__all__: list[Any] = []
