"""The paper's sensors and track (docs/conventions.md §9), and conversions between file and model units.

A *truth* dict (what the simulated sensor hides, in file units: deg, mm, px) holds ``alpha_deg``,
``beta_deg``, the install error ``phi_x_deg``, ``phi_y_deg``, ``phi_z_deg`` (``M_P^C = A_z(φz) A_y(φy)
A_x(φx)``) and ``fovs``: per FOV ``id``, the structure angles ``yaw_deg``, ``pitch_deg``, ``roll_deg`` of
``M_C^{S_i}``, ``f_mm``, ``x0_px``, ``y0_px``, ``q1`` (mm⁻²), ``q2`` (mm⁻⁴), ``p1``, ``p2`` (mm⁻¹).
A *nominal* block is a ``multifov-dataset/1`` descriptor's ``sensor``/``turntable``/``star_simulator``.
"""
from __future__ import annotations

import copy
from typing import Any

import numpy as np

from . import rotations as rz

# model name -> (file key, factor file->model)
FILE_KEYS: dict[str, tuple[str, float]] = {
    "yaw": ("yaw_deg", np.pi / 180), "pitch": ("pitch_deg", np.pi / 180), "roll": ("roll_deg", np.pi / 180),
    "f": ("f_mm", 1.0), "x0": ("x0_px", 1.0), "y0": ("y0_px", 1.0),
    "q1": ("q1", 1.0), "q2": ("q2", 1.0), "p1": ("p1", 1.0), "p2": ("p2", 1.0),
}


def fov_values(entry: dict[str, Any]) -> dict[str, float]:
    """Model values (rad, mm, px) of a descriptor/truth FOV entry (file units); absent keys are skipped."""
    return {name: float(entry[key]) * k for name, (key, k) in FILE_KEYS.items() if key in entry}


PAPER_3FOV_NOMINAL: dict[str, Any] = {
    "sensor": {"pixel_pitch_mm": 0.0055, "image_size_px": [2048, 2048], "fovs": [
        {"id": i + 1, "f_mm": 64.4, "x0_px": 1024, "y0_px": 1024, "yaw_deg": 120 * i, "pitch_deg": -30, "roll_deg": 0}
        for i in range(3)]},
    "turntable": {"axes": {"outer": [1, 0, 0], "middle": [0, 1, 0], "inner": [0, 0, 1]}},
    "star_simulator": {"alpha_deg": 0, "beta_deg": 90},
    "centroid_sigma_px": 0.05,
}

# Table 1 (FOV3's q2 read as 1.96e-7, docs/conventions.md §9)
PAPER_3FOV_TRUTH: dict[str, Any] = {
    "alpha_deg": 73.2, "beta_deg": 89.7, "phi_x_deg": 0.16, "phi_y_deg": -0.12, "phi_z_deg": 0.17,
    "fovs": [
        {"id": 1, "f_mm": 64.43, "x0_px": 1014, "y0_px": 1005, "q1": -1.35e-5, "q2": 2.15e-7, "p1": 3.85e-5,
         "p2": 1.10e-5, "yaw_deg": 0.24, "pitch_deg": -29.95, "roll_deg": 0.03},
        {"id": 2, "f_mm": 64.38, "x0_px": 1035, "y0_px": 999, "q1": -1.56e-5, "q2": 2.07e-7, "p1": -2.15e-5,
         "p2": 8.84e-6, "yaw_deg": 119.86, "pitch_deg": -30.13, "roll_deg": 0.08},
        {"id": 3, "f_mm": 64.51, "x0_px": 997, "y0_px": 1015, "q1": -1.43e-5, "q2": 1.96e-7, "p1": 9.37e-6,
         "p2": 1.39e-5, "yaw_deg": 240.11, "pitch_deg": -30.01, "roll_deg": -0.17},
    ],
}

# The prototype of section 4: nominal as printed; intrinsics from Table 2, angles and star invented (small offsets).
DUAL_FOV_NOMINAL: dict[str, Any] = {
    "sensor": {"pixel_pitch_mm": 0.00552, "image_size_px": [2048, 2048], "fovs": [
        {"id": 1, "f_mm": 64.4, "x0_px": 1024, "y0_px": 1024, "yaw_deg": 0, "pitch_deg": -50, "roll_deg": 0},
        {"id": 2, "f_mm": 64.4, "x0_px": 1024, "y0_px": 1024, "yaw_deg": 180, "pitch_deg": -50, "roll_deg": 0}]},
    "turntable": {"axes": {"outer": [1, 0, 0], "middle": [0, 1, 0], "inner": [0, 0, 1]}},
    "star_simulator": {"alpha_deg": 0, "beta_deg": 90},
    "centroid_sigma_px": 0.05,
}
DUAL_FOV_TRUTH: dict[str, Any] = {
    "alpha_deg": -41.0, "beta_deg": 89.8, "phi_x_deg": -0.07, "phi_y_deg": 0.11, "phi_z_deg": -0.21,
    "fovs": [
        {"id": 1, "f_mm": 64.5426, "x0_px": 994.3, "y0_px": 1001.1, "q1": -8.5684e-6, "q2": 1.0074e-7,
         "p1": -4.0130e-5, "p2": 1.6225e-5, "yaw_deg": 0.13, "pitch_deg": -50.08, "roll_deg": 0.06},
        {"id": 2, "f_mm": 64.5156, "x0_px": 1004.9, "y0_px": 1008.0, "q1": -1.2138e-5, "q2": 1.0914e-7,
         "p1": -2.1434e-5, "p2": 2.8171e-5, "yaw_deg": 179.91, "pitch_deg": -49.94, "roll_deg": -0.11},
    ],
}

BUILTIN: dict[str, tuple[dict[str, Any], dict[str, Any]]] = {
    "paper3": (PAPER_3FOV_NOMINAL, PAPER_3FOV_TRUTH),
    "dual": (DUAL_FOV_NOMINAL, DUAL_FOV_TRUTH),
}


def builtin(name: str) -> tuple[dict[str, Any], dict[str, Any]]:
    """Deep copies of a built-in (nominal block, truth): ``paper3`` or ``dual``."""
    if name not in BUILTIN:
        raise KeyError(f"unknown built-in geometry {name!r} (known: {', '.join(BUILTIN)})")
    nominal, truth = BUILTIN[name]
    return copy.deepcopy(nominal), copy.deepcopy(truth)


def install_matrix(truth: dict[str, Any]) -> np.ndarray:
    """M_P^C = A_z(φz) A_y(φy) A_x(φx) of a truth dict (deg)."""
    d = np.pi / 180
    return rz.A_z(truth.get("phi_z_deg", 0.0) * d) @ rz.A_y(truth.get("phi_y_deg", 0.0) * d) @ rz.A_x(truth.get("phi_x_deg", 0.0) * d)


def truth_fov_values(truth: dict[str, Any]) -> dict[int, dict[str, float]]:
    """Model values per FOV of a truth dict: yaw/pitch/roll of the product M_C^{S_i} M_P^C (rad)."""
    mpc = install_matrix(truth)
    out: dict[int, dict[str, float]] = {}
    for entry in truth["fovs"]:
        vals = fov_values(entry)
        nom = (vals.get("yaw", 0.0), vals.get("pitch", 0.0), vals.get("roll", 0.0))
        m = rz.fov_rotation(*nom)[0] @ mpc
        vals["yaw"], vals["pitch"], vals["roll"] = rz.zxz_angles(m, nom)
        out[int(entry["id"])] = vals
    return out
