"""The ``imu_acceptance`` analysis: a calibrated IMU's acceptance run against its ``imu-calibration/1``.

``ctx.args["calibration"]`` (relative to the procedure's folder) is the calibration the IMU is accepted
against. The run (rate segments about each axis and static positions, like ``imu_rate``; a static record)
is fitted again with the base model (imu.md section 3) and each base parameter compared with the
calibration's: what is left after applying the calibration. It measures, per axis or misalignment term:

- ``acc_bias_residual_mg``, ``gyr_bias_residual_deg_h``: fitted − calibrated bias (mg of g₀ = 9.80665 m/s²; deg/h);
- ``acc_scale_residual_ppm``, ``gyr_scale_residual_ppm``: (fitted / calibrated − 1) × 10⁶;
- ``acc_misalignment_residual_mrad``, ``gyr_misalignment_residual_mrad``: fitted − calibrated (mrad);
- ``acc_noise_density_m_s_rh`` (velocity random walk, m/s/√h) and ``gyr_noise_density_deg_rh`` (angle random
  walk, deg/√h): IEEE 952's N of the calibrated outputs of the longest static record (:mod:`.allan`).

Each value carries its standard uncertainty (result ``uncertainties``, k = 2): the residuals the fit's σ of
the fitted parameter (its covariance, imu.md section 3; the calibration's value is the correction applied, a
constant of the measurand "what is left after applying it"), the noise densities Allan's σ of N.

An IMU whose biases or scales moved since its calibration (ageing, a shock) shows here beyond its data sheet.
The model modules load on use (the plugin registers :data:`MEASUREMENTS`).
"""
from __future__ import annotations

import math
from typing import Any

from metrostand.hooks import Measurement

G0 = 9.80665  # m/s² per g (the mg of bias residuals)
AXES = "xyz"
TERMS = ("n_xy", "n_xz", "n_yx", "n_yz", "n_zx", "n_zy")

K = 2.0  # coverage factor of the uncertainties (the fit's dof are thousands: normal, about 95 %)
MEASUREMENTS = tuple(Measurement(name, unit, shape, text, uncertainty=True) for name, unit, shape, text in (
    ("acc_bias_residual_mg", "mg", ("axis",), "accelerometer bias left after the calibration"),
    ("gyr_bias_residual_deg_h", "deg/h", ("axis",), "gyro bias left after the calibration"),
    ("acc_scale_residual_ppm", "ppm", ("axis",), "accelerometer scale factor relative to the calibration's"),
    ("gyr_scale_residual_ppm", "ppm", ("axis",), "gyro scale factor relative to the calibration's"),
    ("acc_misalignment_residual_mrad", "mrad", ("term",), "accelerometer misalignment left after the calibration"),
    ("gyr_misalignment_residual_mrad", "mrad", ("term",), "gyro misalignment left after the calibration"),
    ("acc_noise_density_m_s_rh", "m/s/√h", ("axis",), "velocity random walk N (IEEE 952) of a static record"),
    ("gyr_noise_density_deg_rh", "deg/√h", ("axis",), "angle random walk N (IEEE 952) of a static record"),
))
BIAS_UNIT = {"acc": 1e3 / G0, "gyr": math.degrees(1.0) * 3600.0}  # bias residuals: SI (m/s², rad/s) -> mg, deg/h


def residuals(fitted: dict[str, float], cal: dict[str, float]) -> dict[str, dict[str, float]]:
    """The residual measurements of fitted against calibrated base parameters (SI, as in imu-calibration/1);
    given the fit's σ as ``fitted``, their standard uncertainties (the calibration's values are constants)."""
    out: dict[str, dict[str, float]] = {}
    for t in ("acc", "gyr"):
        out[f"{t}_bias_residual_{'mg' if t == 'acc' else 'deg_h'}"] = {
            a: (fitted[f"{t}.b_{a}"] - cal[f"{t}.b_{a}"]) * BIAS_UNIT[t] for a in AXES}
        out[f"{t}_scale_residual_ppm"] = {a: (fitted[f"{t}.s_{a}"] / cal[f"{t}.s_{a}"] - 1.0) * 1e6 for a in AXES}
        out[f"{t}_misalignment_residual_mrad"] = {n[2:]: (fitted[f"{t}.{n}"] - cal[f"{t}.{n}"]) * 1e3 for n in TERMS}
    return out


def standard_uncertainties(sigma: dict[str, float | None], cal: dict[str, float]) -> dict[str, dict[str, float | None]]:
    """u of each residual of :func:`residuals` from the fit's σ of each base parameter (None: held, unknown)."""
    def scaled(key: str, factor: float) -> float | None:
        return None if sigma[key] is None else sigma[key] * factor

    out: dict[str, dict[str, float | None]] = {}
    for t in ("acc", "gyr"):
        out[f"{t}_bias_residual_{'mg' if t == 'acc' else 'deg_h'}"] = {a: scaled(f"{t}.b_{a}", BIAS_UNIT[t]) for a in AXES}
        out[f"{t}_scale_residual_ppm"] = {a: scaled(f"{t}.s_{a}", 1e6 / abs(cal[f"{t}.s_{a}"])) for a in AXES}
        out[f"{t}_misalignment_residual_mrad"] = {n[2:]: scaled(f"{t}.{n}", 1e3) for n in TERMS}
    return out


def fitted_residuals(ds: Any, cal: dict[str, float]) -> tuple[dict[str, Any], dict[str, Any]]:
    """The residual measurements of an acceptance data set (:class:`.dataset.ImuDataset`) against the calibrated
    base parameters ``cal`` (SI), and their standard uncertainties: the base model fitted to the data set."""
    from .calibrate import fit_dataset
    from .runlog import held

    fit = fit_dataset(ds, fixed=held(ds))
    fitted = {k: float(v) for k, v in zip(fit.keys, fit.p) if k in cal}
    sigma = {k: (float(s) if f else None) for k, s, f in zip(fit.keys, fit.sigma, fit.free) if k in cal}
    return residuals(fitted, cal), standard_uncertainties(sigma, cal)


def measure(ds: Any, cal: dict[str, float]) -> tuple[dict[str, Any], dict[str, Any], dict[str, Any]]:
    """Every measurement of an acceptance data set against ``cal``: (values, uncertainties {name: {"u", "k"}},
    the noise record's segment and duration)."""
    import numpy as np

    from .allan import allan_report
    from .model import BASE_NAMES

    values, u = fitted_residuals(ds, cal)
    noise = allan_report(ds, None, np.array([cal[k] for k in BASE_NAMES]))
    for t, name in (("acc", "acc_noise_density_m_s_rh"), ("gyr", "gyr_noise_density_deg_rh")):
        values[name] = {a: noise["axes"][f"{t}_{a}"]["N"] for a in AXES}
        u[name] = {a: noise["axes"][f"{t}_{a}"]["N_sigma"] for a in AXES}
    return values, {name: {"u": x, "k": K} for name, x in u.items()}, {"segment": noise["segment"], "duration_s": noise["duration_s"]}


def check_unit(ctx: Any) -> None:
    """Refuse (a UserError, before anything moves) a calibration whose ``sensor.serial`` is not the serial of the
    unit under test (``ctx.unit``); either serial unknown: not refused."""
    from .calibrate import FORMAT

    doc, source = ctx.reference("calibration", FORMAT, "imu_acceptance")
    ctx.refuse_other_unit((doc.get("sensor") or {}).get("serial") or "", source)


def run(points: list[Any], ctx: Any) -> dict[str, Any]:
    from .calibrate import FORMAT
    from .model import BASE_NAMES
    from .runlog import dataset_from_points, held

    doc, source = ctx.reference("calibration", FORMAT, "imu_acceptance")
    cal = {k: float(doc["parameters"][k]["value"]) for k in BASE_NAMES}
    ds = dataset_from_points(points, ctx.stand, ctx.nominal, str(ctx.stand.get("name") or "imu"), test_fraction=0.0)
    measured, uncertainties, record = measure(ds, cal)
    return {"calibration": source, "samples": int(len(ds.t_s)), "noise_record": record, "held": held(ds),
            "measurements": measured, "uncertainties": uncertainties}


def summarize(doc: dict[str, Any]) -> list[str]:
    lines = [f"{doc['samples']} samples against {doc['calibration']['path']}"]
    lines += [f"{name}: " + ", ".join(f"{k} {v:.3g}" if v is not None else f"{k} —" for k, v in values.items())
              for name, values in doc["measurements"].items()]
    return lines
