"""The IMU measurement model of imu.md sections 2–4, used both to simulate and to fit.

Everything the model needs of the table's motion is a :class:`Rows` table: one row per sample (to
simulate) or per segment (to fit: the row holds the mean of every quantity over the segment's samples).
Because the base model and every catalogue effect are linear in those quantities — ``u``, ``u ⊙ u``,
``[ω]×² + [ω̇]×``, ``f × ω`` … — a segment's mean output is the model of the segment's mean row exactly,
so averaging loses nothing (to first order in the time offset, which is itself first order).

Per triad s ∈ {acc, gyr} (imu.md section 3 with the effects of section 4)::

    y_s = D_s [(I + N_s)(u_s + Σ δu_s) + Σ e_s] + b_s

where ``δu`` are effects on what the triad senses (B frame, SI) and ``e`` effects on its output before
the scale (g-sensitivity, scale-factor non-linearity). Parameters: the 24 base names of the spec, then
each effect's. Outputs and biases are in output units (SI after the reader's unit conversion, or counts).
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, ClassVar, Sequence

import numpy as np

from metrostand.plugins.multifov import rotations as rz

TRIADS = ("acc", "gyr")
AXES = "xyz"
MISALIGNMENT = ("n_xy", "n_xz", "n_yx", "n_yz", "n_zx", "n_zy")
_N_INDEX = [(0, 1), (0, 2), (1, 0), (1, 2), (2, 0), (2, 1)]  # (row, column) of each misalignment term in N
EARTH_RATE_RADPS = 7.2921150e-5  # imu.md section 4


def base_names(triad: str) -> list[str]:
    """The 12 base names of one triad in the spec's order: scales, misalignments, biases."""
    return ([f"{triad}.s_{a}" for a in AXES] + [f"{triad}.{n}" for n in MISALIGNMENT]
            + [f"{triad}.b_{a}" for a in AXES])


BASE_NAMES: list[str] = base_names("acc") + base_names("gyr")


def base_units(units: dict[str, str]) -> dict[str, str]:
    """The unit of each base parameter for output units ``{"acc": ..., "gyr": ...}`` (after conversion)."""
    si = {"acc": "m/s^2", "gyr": "rad/s"}
    out: dict[str, str] = {}
    for t in TRIADS:
        o = units.get(t, si[t])
        for a in AXES:
            out[f"{t}.s_{a}"] = "1" if o == si[t] else f"{o} per {si[t]}"
            out[f"{t}.b_{a}"] = o
        for n in MISALIGNMENT:
            out[f"{t}.{n}"] = "rad"
    return out


def triad_matrix(p: np.ndarray, triad: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(D diagonal (3,), I + N (3, 3), b (3,)) of triad 0 (acc) or 1 (gyr) from the parameter vector."""
    q = p[12 * triad: 12 * triad + 12]
    m = np.eye(3)
    for k, (i, j) in enumerate(_N_INDEX):
        m[i, j] = q[3 + k]
    return q[:3], m, q[9:12]


def inverse(p: np.ndarray, triad: int, y: np.ndarray) -> np.ndarray:
    """What a user applies to raw outputs (imu.md section 3): u = (I + N)⁻¹ D⁻¹ (y − b), y (n, 3)."""
    d, m, b = triad_matrix(p, triad)
    return np.linalg.solve(m, ((np.asarray(y, float) - b) / d).T).T


@dataclass
class Rows:
    """The table state the model sees, per row (a sample, or a segment's mean over its samples).

    B-frame quantities (SI, after the nominal mounting ``M_P^B``): ``u_acc`` specific force (m/s²),
    ``u_gyr`` angular rate (rad/s), ``uu_acc`` / ``uu_gyr`` their squares; ``lever`` (n, 3, 3) the matrix
    M([ω]×² + [ω̇]×) that maps a lever arm in P to a specific force in B; ``du_acc`` / ``du_gyr`` the rates
    of change of u (per s); ``north_B`` / ``up_B`` the site's north and up seen by the IMU; ``tilt`` (n, 3, 2)
    the change of u_acc per tilt angle of a static segment (zero elsewhere). ``use`` (n, 2): rows the fit
    uses per triad; ``n`` samples per row; ``segment`` its label; ``static`` whether it is a static row.
    """

    u_acc: np.ndarray
    u_gyr: np.ndarray
    uu_acc: np.ndarray
    uu_gyr: np.ndarray
    lever: np.ndarray
    du_acc: np.ndarray
    du_gyr: np.ndarray
    north_B: np.ndarray
    up_B: np.ndarray
    tilt: np.ndarray
    use: np.ndarray
    n: np.ndarray
    segment: np.ndarray
    static: np.ndarray
    test: np.ndarray
    on_table: bool = True  # False: hand-held data, no encoder angles (no P frame: Earth rate, lever arm unseen)

    def __len__(self) -> int:
        return len(self.n)

    def subset(self, mask: np.ndarray) -> Rows:
        arrays = {k: v[mask] for k, v in self.__dict__.items() if isinstance(v, np.ndarray)}
        return replace(self, **arrays)

    @property
    def static_labels(self) -> list[str]:
        """Labels of the static segments, in row order (the tilt parameters' keys)."""
        return list(dict.fromkeys(self.segment[self.static].tolist()))


def table_rows(angles_rad: np.ndarray, rates_rps: np.ndarray, accel_rps2: np.ndarray, axes: np.ndarray,
               site: dict[str, Any], mount: np.ndarray, *, static: np.ndarray, segment: np.ndarray,
               use: np.ndarray, test: np.ndarray) -> Rows:
    """Per-sample :class:`Rows` from encoder angles (n, 3) rad, axis rates (n, 3) rad/s and accelerations
    (n, 3) rad/s² (outer, middle, inner), the axes (3, 3) rows a_o, a_m, a_i, the site (``g_mps2``,
    ``up_T``, ``north_T``) and the nominal mounting M_P^B (3, 3).

    Computed on (3, n) component arrays (one contiguous array per vector component: no small inner axes)."""
    up_T, north_T = np.asarray(site["up_T"], float), np.asarray(site["north_T"], float)
    g = float(site["g_mps2"])
    n = len(angles_rad)
    th, rate, accel = np.asarray(angles_rad, float).T, np.asarray(rates_rps, float).T, np.asarray(accel_rps2, float).T
    cos_sin = [(np.cos(th[k]), -np.sin(th[k])) for k in range(3)]  # the turns back: Rot(a_k, −θ_k)

    def back(v: np.ndarray, upto: int) -> np.ndarray:
        """R_kᵀ … R_iᵀ v for the axes from ``upto`` inwards (innermost applied last), (3, n)."""
        v = np.broadcast_to(np.asarray(v, float)[:, None], (3, n))
        for k in range(upto, 3):
            v = _turn(v, axes[k], *cos_sin[k])
        return v

    up_P, north_P = back(up_T, 0), back(north_T, 0)
    # ω_P = R_iᵀ R_mᵀ a_o θ̇_o + R_iᵀ a_m θ̇_m + a_i θ̇_i (imu.md section 2), and its time derivative
    v_o, v_m = back(axes[0], 1), back(axes[1], 2)
    v_i = np.broadcast_to(np.asarray(axes[2], float)[:, None], (3, n))
    w_P = v_o * rate[0] + v_m * rate[1] + v_i * rate[2]
    w_m = v_m * rate[1]  # rate of the middle-rotated frame relative to the outer one ...
    w_i = v_i * rate[2]
    # d/dt (R_iᵀ x) = −ω_i × R_iᵀ x for a vector fixed in the outer frame etc.
    dv_o = -_cross(w_m + w_i, v_o)
    dv_m = -_cross(w_i, v_m)
    wdot_P = v_o * accel[0] + v_m * accel[1] + v_i * accel[2] + dv_o * rate[0] + dv_m * rate[1]
    f_P = g * up_P
    M = np.asarray(mount, float)
    # [ω]×² + [ω̇]× = ω ωᵀ − |ω|² I + [ω̇]× (3, 3, n), then M times it
    L = w_P[:, None, :] * w_P[None, :, :]
    L -= np.eye(3)[:, :, None] * np.einsum("in,in->n", w_P, w_P)
    for (i, j), (k, sign) in _SKEW.items():
        L[i, j] += sign * wdot_P[k]
    lever = np.ascontiguousarray(np.tensordot(M, L, axes=(1, 0)).transpose(2, 0, 1))

    def in_B(v: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray((M @ v).T)

    u_acc, u_gyr = in_B(f_P), in_B(w_P)
    tilt = np.zeros((n, 3, 2))
    tilt[static] = _tilt_columns(u_acc[static])
    return Rows(u_acc, u_gyr, u_acc**2, u_gyr**2, lever, in_B(_cross(f_P, w_P)), in_B(wdot_P),
                in_B(north_P), in_B(up_P), tilt, use, np.ones(n), segment, static, test)


_SKEW = {(0, 1): (2, -1.0), (0, 2): (1, 1.0), (1, 0): (2, 1.0), (1, 2): (0, -1.0), (2, 0): (1, -1.0), (2, 1): (0, 1.0)}
# the entries of [w]×: (row, column) -> (component of w, sign)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a × b of (3, n) component arrays."""
    return np.stack([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _turn(v: np.ndarray, a: np.ndarray, c: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Rot(a, θ) v by Rodrigues' formula for (3, n) component arrays v, a unit axis (3,), c = cos θ, s = sin θ (n,)."""
    a = np.asarray(a, float)
    av = a[0] * v[0] + a[1] * v[1] + a[2] * v[2]
    axv = np.stack([a[1] * v[2] - a[2] * v[1], a[2] * v[0] - a[0] * v[2], a[0] * v[1] - a[1] * v[0]])
    return v * c + axv * s + a[:, None] * ((1 - c) * av)


def _tilt_columns(u: np.ndarray) -> np.ndarray:
    """∂u/∂(tilt_1, tilt_2) (n, 3, 2): u turned by small angles about two axes perpendicular to it.

    The first axis is u × e_k with e_k the coordinate axis least aligned with u, the second u × (first)."""
    un = u / np.linalg.norm(u, axis=1, keepdims=True)
    ek = np.eye(3)[np.argmin(np.abs(un), axis=1)]
    e1 = np.cross(un, ek)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(un, e1)
    return np.stack([np.cross(e1, u), np.cross(e2, u)], axis=2)


def hand_rows(u_acc: np.ndarray, u_gyr: np.ndarray, *, static: np.ndarray, segment: np.ndarray,
              use: np.ndarray, test: np.ndarray, uu_gyr: np.ndarray | None = None) -> Rows:
    """:class:`Rows` of data recorded without a turntable: the specific force and rate in B are known only
    from the segments' nominal ``up_B`` and ``axis_B · angle / duration`` (no P frame, no site). A hand-held
    turn's rate profile is unknown: ``uu_gyr`` (its square, for second-order terms) may come from the outputs."""
    k = len(u_acc)
    z3, z33 = np.zeros((k, 3)), np.zeros((k, 3, 3))
    tilt = np.zeros((k, 3, 2))
    tilt[static] = _tilt_columns(u_acc[static])
    return Rows(u_acc, u_gyr, u_acc**2, u_gyr**2 if uu_gyr is None else uu_gyr, z33, z3, z3, z3, z3, tilt, use,
                np.ones(k), segment, static, test, on_table=False)


def segment_means(rows: Rows, key: np.ndarray, *extra: np.ndarray) -> tuple[Rows, list[np.ndarray]]:
    """Rows (and ``extra`` per-row arrays) averaged over groups of equal ``key`` (integers 0..G−1 in order
    of first appearance), each row weighted by its ``n`` samples; ``n`` of a group is their sum; flags are
    its first row's."""
    # rows of one group usually follow each other (a table's runs): then no permutation (and no copy) is needed
    order = slice(None) if np.all(key[1:] >= key[:-1]) else np.argsort(key, kind="stable")
    k = key[order]
    starts = np.flatnonzero(np.r_[True, k[1:] != k[:-1]])
    w = rows.n[order]
    counts = np.add.reduceat(w, starts)

    def mean(v: np.ndarray) -> np.ndarray:
        shape = (-1,) + (1,) * (v.ndim - 1)
        return np.add.reduceat(v[order] * w.reshape(shape), starts, axis=0) / counts.reshape(shape)

    out: dict[str, Any] = {}
    for name, v in rows.__dict__.items():
        if not isinstance(v, np.ndarray):
            continue
        if name == "n":
            out[name] = np.add.reduceat(v[order], starts)
        elif v.dtype.kind == "f":
            out[name] = mean(v)
        else:
            out[name] = v[order][starts]
    return replace(rows, **out), [mean(e) for e in extra]


class Effect:
    """A catalogue effect (imu.md section 4): named parameters and their contribution to the rows.

    ``contribution(q, rows)`` returns ``(du (n, 6), dJu (n, 6, k), e (n, 6), dJe (n, 6, k))``: the change of
    what the triads sense (acc columns 0–2, gyr 3–5; B frame, SI) and the output term before the scale,
    each with its derivatives by the effect's k parameters ``q``.
    """

    id: ClassVar[str] = ""
    units: ClassVar[dict[str, str]] = {}
    typical: ClassVar[dict[str, tuple[float, float]]] = {}  # realistic magnitudes (draws, stated size)
    reveal: ClassVar[str] = ""  # the procedure that makes the effect visible when the base model absorbs it
    needs_table: ClassVar[str | None] = None  # why hand-held data (no encoders) cannot show it, if they cannot
    nested: ClassVar[bool] = True  # some parameter value switches it off: the model without it is a special case

    def names(self, rows: Rows) -> list[str]:
        """Parameter names (without the effect id)."""
        return list(self.units)

    def keys(self, rows: Rows) -> list[str]:
        return [f"{self.id}.{n}" for n in self.names(rows)]

    def unit(self, name: str) -> str:
        return self.units.get(name.split("[")[0], "")

    def applicable(self, rows: Rows) -> str | None:
        """None when the rows can show the effect at all, else why not (e.g. no encoder angles)."""
        return self.needs_table if not rows.on_table else None

    def contribution(self, q: np.ndarray, rows: Rows) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        raise NotImplementedError


@dataclass
class ImuModel:
    """Base model plus effects; the parameter vector is the 24 base parameters then each effect's."""

    effects: Sequence[Effect] = ()

    def keys(self, rows: Rows) -> list[str]:
        return BASE_NAMES + [k for e in self.effects for k in e.keys(rows)]

    def predict(self, p: np.ndarray, rows: Rows, jac: bool = False) -> tuple[np.ndarray, np.ndarray | None]:
        """Outputs (n, 6) (acc x y z, gyr x y z) and, with ``jac``, their derivatives (n, 6, len(p))."""
        n = len(rows)
        u = np.concatenate([rows.u_acc, rows.u_gyr], axis=1)
        e = np.zeros((n, 6))
        cols: list[tuple[slice, np.ndarray, np.ndarray]] = []
        at = 24
        for eff in self.effects:
            k = len(eff.keys(rows))
            du, dju, de, dje = eff.contribution(p[at: at + k], rows)
            u = u + du
            e = e + de
            cols.append((slice(at, at + k), dju, dje))
            at += k
        y = np.empty((n, 6))
        J = np.zeros((n, 6, len(p))) if jac else None
        for t in range(2):
            d, m, b = triad_matrix(p, t)
            ut = u[:, 3 * t: 3 * t + 3]
            inner = ut @ m.T + e[:, 3 * t: 3 * t + 3]
            y[:, 3 * t: 3 * t + 3] = inner * d + b
            if J is None:
                continue
            base = 12 * t
            for a in range(3):
                J[:, 3 * t + a, base + a] = inner[:, a]
                J[:, 3 * t + a, base + 9 + a] = 1.0
            for k, (i, j) in enumerate(_N_INDEX):
                J[:, 3 * t + i, base + 3 + k] = d[i] * ut[:, j]
            for sl, dju, dje in cols:
                J[:, 3 * t: 3 * t + 3, sl] = d[None, :, None] * (
                    np.einsum("ij,njk->nik", m, dju[:, 3 * t: 3 * t + 3]) + dje[:, 3 * t: 3 * t + 3])
        return y, J
