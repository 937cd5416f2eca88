"""The IMU effects catalogue of imu.md section 4, as :class:`~.model.Effect` extensions of the one model.

Each effect is a class registered in :data:`EFFECTS` by id (a vendor adds one with :func:`register`);
``outliers`` is a mode (samples rejected before averaging), not a term of the model, and lives in
:mod:`.diagnose`. Typical magnitudes are those of MEMS and tactical-grade IMUs; they set the draws of the
tests and the stated size at which the diagnosis judges what a procedure cannot see.
"""
from __future__ import annotations

from typing import Any, Callable

import numpy as np

from .model import AXES, EARTH_RATE_RADPS, Effect, Rows

EFFECTS: dict[str, type[Effect]] = {}


def register(cls: type[Effect]) -> type[Effect]:
    """Add an effect class to the catalogue under its ``id``."""
    EFFECTS[cls.id] = cls
    return cls


def build(spec: dict[str, Any] | str, rows: Rows | None = None) -> tuple[Effect, dict[str, float]]:
    """An effect from ``{"id": ..., name: value, ...}`` (a stand's or a test's), and its injected values."""
    spec = {"id": spec} if isinstance(spec, str) else dict(spec)
    eid = spec.pop("id")
    if eid not in EFFECTS:
        raise ValueError(f"unknown IMU effect {eid!r} (known: {', '.join(sorted(EFFECTS))}, outliers)")
    return EFFECTS[eid](), {k: float(v) for k, v in spec.items()}


def _zeros(n: int, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    return np.zeros((n, 6)), np.zeros((n, 6, k)), np.zeros((n, 6)), np.zeros((n, 6, k))


@register
class GSensitivity(Effect):
    """y_gyr += D_gyr G u_acc: a gyro output that follows the specific force (MEMS proof-mass coupling)."""

    id = "g_sensitivity"
    units = {f"gyr.g_{i}{j}": "rad/s per m/s^2" for i in AXES for j in AXES}
    typical = {k: (2e-5, 2e-4) for k in units}
    reveal = "static positions with the gyro biases seen under several gravity directions (≥ 6 faces)"

    def contribution(self, q, rows):
        n = len(rows)
        du, dju, e, dje = _zeros(n, 9)
        G = q.reshape(3, 3)
        e[:, 3:] = rows.u_acc @ G.T
        for i in range(3):
            dje[:, 3 + i, 3 * i: 3 * i + 3] = rows.u_acc
        return du, dju, e, dje


@register
class ScaleFactorNonlinearity(Effect):
    """y_s += D_s (k2 ⊙ u_s ⊙ u_s): a quadratic term of each axis' response."""

    id = "scale_factor_nonlinearity"
    units = {**{f"acc.k2_{a}": "per m/s^2" for a in AXES}, **{f"gyr.k2_{a}": "per rad/s" for a in AXES}}
    typical = {**{f"acc.k2_{a}": (2e-5, 2e-4) for a in AXES}, **{f"gyr.k2_{a}": (2e-4, 2e-3) for a in AXES}}
    reveal = "rates of both signs and several magnitudes about each axis (gyro), ±1 g on each axis (acc)"

    def contribution(self, q, rows):
        n = len(rows)
        du, dju, e, dje = _zeros(n, 6)
        uu = np.concatenate([rows.uu_acc, rows.uu_gyr], axis=1)
        e[:] = uu * q
        for c in range(6):
            dje[:, c, c] = uu[:, c]
        return du, dju, e, dje


@register
class EarthRate(Effect):
    """ω_P += R(θ)ᵀ Ω (cos φ north_T + sin φ up_T): the gyros see the Earth turning (latitude φ, deg)."""

    id = "earth_rate"
    units = {"latitude_deg": "deg"}
    typical = {"latitude_deg": (30.0, 60.0)}
    reveal = "static positions in several headings with a gyro whose noise over the record is below Ω·cos φ"
    needs_table = "needs the table's orientation (no heading without encoders)"
    nested = False  # the Earth turns at every latitude: no value of φ gives the model without it

    def contribution(self, q, rows):
        n = len(rows)
        du, dju, e, dje = _zeros(n, 1)
        phi = np.deg2rad(q[0])
        du[:, 3:] = EARTH_RATE_RADPS * (np.cos(phi) * rows.north_B + np.sin(phi) * rows.up_B)
        dju[:, 3:, 0] = EARTH_RATE_RADPS * (-np.sin(phi) * rows.north_B + np.cos(phi) * rows.up_B) * np.pi / 180
        return du, dju, e, dje


@register
class LeverArm(Effect):
    """f_P += ω_P × (ω_P × r) + ω̇_P × r: the accelerometers at r (m, in P) from the axes' intersection."""

    id = "lever_arm"
    units = {"r_x": "m", "r_y": "m", "r_z": "m"}
    typical = {k: (0.02, 0.2) for k in units}
    reveal = "high rates (≥ 100 deg/s) about each axis, so that the centripetal ω²r exceeds the acc noise"
    needs_table = "needs the table's rates (hand-held turns have none)"

    def contribution(self, q, rows):
        n = len(rows)
        du, dju, e, dje = _zeros(n, 3)
        du[:, :3] = rows.lever @ q
        dju[:, :3, :] = rows.lever
        return du, dju, e, dje


@register
class TimeOffset(Effect):
    """The IMU's sample at its time t sees the table at t + dt (first order: u + dt·u̇)."""

    id = "time_offset"
    units = {"dt_s": "s"}
    typical = {"dt_s": (1e-3, 1e-2)}
    reveal = "rate segments about horizontal axes (gravity turning in the IMU) or accelerating segments"
    needs_table = "needs the table's motion with time stamps"

    def contribution(self, q, rows):
        n = len(rows)
        du, dju, e, dje = _zeros(n, 1)
        d = np.concatenate([rows.du_acc, rows.du_gyr], axis=1)
        du[:] = q[0] * d
        dju[:, :, 0] = d
        return du, dju, e, dje


@register
class SegmentOrientation(Effect):
    """Each static segment's true up turned by two small angles (rad) about the axes perpendicular to it."""

    id = "segment_orientation"
    units = {"tilt_1": "rad", "tilt_2": "rad"}
    typical = {"tilt_1": (2e-3, 2e-2), "tilt_2": (2e-3, 2e-2)}
    reveal = "more static positions, e.g. 24: tilts, scales and misalignments separate with ≥ 2 × positions − 3 + 12 rows"

    def names(self, rows):
        """Two tilts per static segment, but the first segment's and the second's first: a common small turn of
        all segments is a change of the frame the misalignments refer to (three gauge angles)."""
        return [f"tilt_{k}[{label}]" for i, label in enumerate(rows.static_labels) for k in (1, 2) if 2 * i + k > 3]

    def contribution(self, q, rows):
        n = len(rows)
        labels = rows.static_labels
        full = np.zeros((n, 3, 2 * len(labels)))
        index = {label: i for i, label in enumerate(labels)}
        for r in np.flatnonzero(rows.static):
            i = index[rows.segment[r]]
            full[r, :, 2 * i: 2 * i + 2] = rows.tilt[r]
        du, dju, e, dje = _zeros(n, len(q))
        dju[:, :3, :] = full[:, :, 3:]
        du[:, :3] = np.einsum("nik,k->ni", dju[:, :3, :], q)
        return du, dju, e, dje


def draw(eid: str, rng: np.random.Generator, rows: Rows) -> dict[str, float]:
    """Random realistic values (log-uniform magnitude, random sign) of every parameter of an effect."""
    eff = EFFECTS[eid]()
    out: dict[str, float] = {}
    for name in eff.names(rows):
        lo, hi = eff.typical[name.split("[")[0]]
        v = float(np.exp(rng.uniform(np.log(lo), np.log(hi))))
        out[name] = v if eid == "earth_rate" else v * rng.choice([-1.0, 1.0])
    return out


def stated(eid: str, rows: Rows) -> dict[str, float]:
    """The stated magnitude of every parameter (geometric mean of its typical range, alternating signs)."""
    eff = EFFECTS[eid]()
    names = eff.names(rows)
    return {n: float(np.sqrt(np.prod(eff.typical[n.split("[")[0]]))) * (1 if k % 2 == 0 or eid == "earth_rate" else -1)
            for k, n in enumerate(names)}


def vector(effects: list[Effect], rows: Rows, values: list[dict[str, float]], start: Callable[[str], float]) -> np.ndarray:
    """The effects' part of a parameter vector: ``values`` where given, else ``start(key)``."""
    out = []
    for eff, vals in zip(effects, values):
        for name in eff.names(rows):
            out.append(vals.get(name, start(f"{eff.id}.{name}")))
    return np.asarray(out, float)
