"""``inclino_calibration``: bias (deg) and scale error of the inclinometer from a sweep's points.

Least squares of ``tilt = bias + (1 + scale) * outer`` over the ``cal`` points' samples (outer: the
stage's reported angle, deg); the ``test`` points' rms residual checks it. The stand's
``nominal.inclino`` section gives the values the result is compared against. With ``args.csv`` the
data set is written as ``inclino-dataset/1``: CSV ``point,role,t_s,outer_deg,tilt_deg``.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

NOMINAL_SCHEMA = {"type": "object", "additionalProperties": False, "required": ["bias_deg", "scale"], "properties": {
    "bias_deg": {"type": "number"}, "scale": {"type": "number"}, "sensor": {"type": "string"}}}


def dataset(points: list[Any], sensor: str | None = None) -> dict[str, np.ndarray]:
    """Columns of the sweep's samples: point, test flag, t_s, outer_deg, tilt_deg."""
    cols: dict[str, list] = {"point": [], "test": [], "t_s": [], "outer_deg": [], "tilt_deg": []}
    for p in points:
        if p.tags.get("segment") != "sweep":
            continue
        for r in p.readings:
            if "tilt" not in r.values or (sensor and r.device != sensor):
                continue
            n = len(r)
            cols["point"] += [p.index] * n
            cols["test"] += [p.role == "test"] * n
            cols["t_s"] += r.t_s.tolist()
            cols["outer_deg"] += [p.angles_deg["outer"]] * n
            cols["tilt_deg"] += r.values["tilt"].tolist()
    return {k: np.asarray(v) for k, v in cols.items()}


def calibrate(points: list[Any], ctx: Any) -> dict[str, Any]:
    nominal = ctx.nominal or {}
    ds = dataset(points, nominal.get("sensor"))
    cal = ~ds["test"]
    if cal.sum() < 2 or np.ptp(ds["outer_deg"][cal]) == 0:
        raise ValueError("inclino_calibration needs cal samples at two outer angles at least")
    A = np.column_stack([np.ones(cal.sum()), ds["outer_deg"][cal]])
    (bias, gain), *_ = np.linalg.lstsq(A, ds["tilt_deg"][cal], rcond=None)
    resid = ds["tilt_deg"] - (bias + gain * ds["outer_deg"])
    out = {"format": "inclino-calibration/1", "samples": int(len(resid)), "bias_deg": float(bias), "scale": float(gain - 1.0),
           "cal_rms_deg": float(np.sqrt(np.mean(resid[cal] ** 2))),
           "test_rms_deg": float(np.sqrt(np.mean(resid[~cal] ** 2))) if (~cal).any() else None,
           "vs_nominal": {"bias_deg": float(bias - nominal.get("bias_deg", 0.0)), "scale": float(gain - 1.0 - nominal.get("scale", 0.0))}}
    if ctx.args.get("csv"):
        path = Path(ctx.out_dir) / ctx.args["csv"]
        path.parent.mkdir(parents=True, exist_ok=True)
        rows = [f"{p},{'test' if t else 'cal'},{ts!r},{o!r},{v!r}" for p, t, ts, o, v in
                zip(ds["point"].tolist(), ds["test"].tolist(), ds["t_s"].tolist(), ds["outer_deg"].tolist(), ds["tilt_deg"].tolist())]
        path.write_text("\n".join(["point,role,t_s,outer_deg,tilt_deg", *rows]) + "\n", encoding="utf-8")
    return out


def summarize(doc: dict[str, Any]) -> list[str]:
    return [f"bias {doc['bias_deg']:.5f} deg, scale error {doc['scale']:.2e} over {doc['samples']} samples, "
            f"cal rms {doc['cal_rms_deg']:.5f} deg"]
