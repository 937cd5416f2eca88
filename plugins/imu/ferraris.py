"""The reference a user would otherwise pick on a Ferraris session: imucal's closed form, on the same data,
in the spec's parametrisation, and both methods' calibrated statics and turns section by section.

imucal is a test-only dependency (the ``test`` extra): imported inside the functions.
imucal's model: acc u = R_a⁻¹ K_a⁻¹ (y − b_a); gyro ω = R_g⁻¹ K_g⁻¹ (y − b_g − K_ga u_acc). In the spec's
terms D (I + N) = K R, so s_i = k_i R_ii, n_ij = R_ij / R_ii, b = b; and K_ga = D_gyr G (the
``g_sensitivity`` effect), which the spec's base model does not have.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from metrostand.errors import UserError

from .calibrate import calibrated
from .dataset import ImuDataset
from .importer import STATICS, TURNS
from .model import MISALIGNMENT

_N = [(0, 1), (0, 2), (1, 0), (1, 2), (2, 0), (2, 1)]


def imucal_info(ds: ImuDataset) -> Any:
    """imucal's FerrarisCalibrationInfo from the data set's sections (acc m/s², gyro deg/s, as imucal)."""
    try:
        from imucal import FerrarisCalibration, FerrarisSignalRegions
    except ImportError:
        raise UserError("the comparison needs imucal", hint="pip install 'metrostand[test]'") from None
    acc, gyr = ds.y[:, :3], np.rad2deg(ds.y[:, 3:])
    regions = {}
    for name in list(STATICS) + list(TURNS):
        sel = ds.segment == name
        regions[f"acc_{name}"], regions[f"gyr_{name}"] = acc[sel], gyr[sel]
    angle = float(ds.segments["x_rot"]["rotation_deg"])
    return FerrarisCalibration(grav=float(ds.site.get("g_mps2", 9.81)), expected_angle=angle).compute(
        FerrarisSignalRegions(**regions), ds.sample_rate_hz, "m/s^2", "deg/s")


def imucal_in_spec_terms(info: Any) -> dict[str, float]:
    """imucal's result as the spec's 24 base parameters (gyro biases rad/s) plus ``gyr.g_ij`` (rad/s per m/s²)."""
    out: dict[str, float] = {}
    for t, (K, R, b, conv) in enumerate(((info.K_a, info.R_a, info.b_a, 1.0), (info.K_g, info.R_g, info.b_g, np.deg2rad(1)))):
        A = K @ R
        triad = ("acc", "gyr")[t]
        for i, a in enumerate("xyz"):
            out[f"{triad}.s_{a}"] = float(A[i, i])
            out[f"{triad}.b_{a}"] = float(b[i] * conv)
        for name, (i, j) in zip(MISALIGNMENT, _N):
            out[f"{triad}.{name}"] = float(A[i, j] / A[i, i])
    G = np.linalg.solve(info.K_g @ info.R_g, info.K_ga) * np.deg2rad(1)  # D(I+N) G = K_ga; K_ga in deg/s per m/s²
    for i, a in enumerate("xyz"):
        for j, b in enumerate("xyz"):
            out[f"gyr.g_{a}{b}"] = float(G[i, j])
    return out


def sections(ds: ImuDataset, p: np.ndarray, info: Any) -> list[dict[str, Any]]:
    """Per Ferraris section: each method's calibrated static specific-force magnitude (m/s²) or turn (deg)."""
    ours = calibrated(ds, p)
    acc_i, gyr_i = info.calibrate(ds.y[:, :3], np.rad2deg(ds.y[:, 3:]), "m/s^2", "deg/s")
    dt = 1.0 / ds.sample_rate_hz
    out = []
    for name in list(STATICS) + list(TURNS):
        sel = ds.segment == name
        if name in STATICS:
            out.append({"section": name, "kind": "static", "expected": float(ds.site.get("g_mps2", 9.81)),
                        "metrostand": float(np.linalg.norm(ours[sel, :3].mean(axis=0))),
                        "imucal": float(np.linalg.norm(acc_i[sel].mean(axis=0)))})
        else:
            axis = TURNS[name]
            out.append({"section": name, "kind": "turn", "expected": float(ds.segments[name]["rotation_deg"]),
                        "metrostand": float(np.rad2deg(ours[sel, 3 + axis].sum() * dt)),
                        "imucal": float(gyr_i[sel, axis].sum() * dt)})
    return out
