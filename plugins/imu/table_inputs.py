"""Type B inputs of the turntable (and of a hand-held session's turns) in the IMU budget: the data set as the fit
would see it when an input is x, so that its rows come from the one model's own table state (``model.table_rows``,
``model.hand_rows``, through :meth:`.dataset.ImuDataset.rows`) — the commanded attitudes perturbed, not a
separate error model.

- ``turntable_angle`` (``axis``): θ_true = θ_reported + x on that axis: one draw per run, one per segment (each
  position's positioning error; ``per_point``) or a·sin(2πθ/P) + b·cos(2πθ/P) of the axis angle (``harmonic``);
- ``turntable_wobble`` (``axis``): the axis' direction turned by x about the two directions perpendicular to it
  (two draws): per run, its orthogonality to the other axes; per segment, its wobble from position to position;
- ``turntable_levelling``: the table's base tilted by x against the local vertical (``up_T`` and ``north_T`` turned
  about the two horizontal directions ``north_T`` and ``up_T × north_T``; two draws);
- ``turn_angle`` (hand-held data only): a turn's known angle (``rotation_deg``) off by x, all turns alike (per
  run) or each its own (per segment).

Angles in rad (SI) inside; the data set keeps degrees.
"""
from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from metrostand.plugins.multifov import rotations as rz
from metrostand.plugins.uncertainty.inputs import TypeBInput, input_error

from .dataset import ImuDataset

AXES = ("outer", "middle", "inner")
TABLE = ("turntable_angle", "turntable_wobble", "turntable_levelling")
HAND = ("turn_angle",)


def directions(inp: TypeBInput) -> int:
    """How many independent directions one draw of ``inp`` has (before ``per_point`` repeats them per segment)."""
    if inp.quantity == "turntable_angle":
        return 2 if inp.varies == "harmonic" else 1
    return 1 if inp.quantity == "turn_angle" else 2


def check(inp: TypeBInput, ds: ImuDataset) -> None:
    """UserError (at the input's declaration) when ``inp`` cannot act on these data."""
    if inp.quantity in TABLE and not ds.on_table:
        _refuse(inp, f"{inp.quantity} needs turntable angles, and these data are hand-held (no encoder angles)",
                "declare turn_angle for a hand-held session's turns, or leave the input out")
    if inp.quantity in HAND and ds.on_table:
        _refuse(inp, "turn_angle is the known angle of a hand-held turn; these data have turntable angles",
                "declare turntable_angle (axis, positioning accuracy) for a turntable")
    if inp.quantity in ("turntable_angle", "turntable_wobble") and inp.axis not in AXES:
        _refuse(inp, f"{inp.quantity} needs the axis it acts on", "add axis: outer, middle or inner")
    if inp.varies == "harmonic" and inp.quantity != "turntable_angle":
        _refuse(inp, f"{inp.quantity}: varies harmonic is defined for turntable_angle only",
                "use per_run (one draw for the run) or per_point (one per segment)")


def _refuse(inp: TypeBInput, what: str, hint: str) -> None:
    raise input_error(inp.where, f"input {inp.id}: {what}", hint)


def perturbed(ds: ImuDataset, inp: TypeBInput, d: int, x: float) -> ImuDataset:
    """``ds`` with direction ``d`` of input ``inp`` at ``x`` (rad): a new data set (its rows computed afresh)."""
    q = inp.quantity
    if q == "turntable_angle":
        k = AXES.index(str(inp.axis))
        shape = np.ones(len(ds))
        if inp.varies == "harmonic":
            phase = 2.0 * np.pi * ds.angles_deg[:, k] / float(inp.period_deg)  # type: ignore[arg-type]
            shape = (np.sin, np.cos)[d](phase)
        angles = ds.angles_deg.copy()
        angles[:, k] += np.rad2deg(x * shape)
        return moved(ds, angles_deg=angles)
    if q == "turntable_wobble":
        k = AXES.index(str(inp.axis))
        axes = np.array(ds.axes, float)
        axes[k] = rz.rot(perpendicular(axes[k])[d], x) @ axes[k]
        return moved(ds, axes=axes)
    if q == "turntable_levelling":
        up, north = (np.asarray(ds.site[k], float) for k in ("up_T", "north_T"))
        turn = rz.rot((north, np.cross(up, north))[d], x)
        return moved(ds, site={**ds.site, "up_T": (turn @ up).tolist(), "north_T": (turn @ north).tolist()})
    segments = {k: ({**v, "rotation_deg": float(v["rotation_deg"]) + np.rad2deg(x)} if "rotation_deg" in v else v)
                for k, v in ds.segments.items()}  # turn_angle
    return moved(ds, segments=segments)


def moved(ds: ImuDataset, **changes: Any) -> ImuDataset:
    """``ds`` with its table state (``angles_deg``, ``axes``, ``site``, ``segments``) changed: a new data set whose
    rows are computed afresh (the original's cached rows stay the original's)."""
    return replace(ds, **changes, _cache={})


def perpendicular(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors perpendicular to ``a`` and to each other."""
    a = np.asarray(a, float) / np.linalg.norm(a)
    e1 = np.cross(a, np.eye(3)[int(np.argmin(np.abs(a)))])
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(a, e1)
