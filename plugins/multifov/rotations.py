"""Rotation helpers of docs/conventions.md §1–4, with analytic derivatives.

``Rot(a, θ)`` is the active right-handed rotation about unit vector ``a``; ``A_k(θ) = Rot(e_k, θ)^T`` the
passive (frame) rotation about axis k. All angles in radians.
"""
from __future__ import annotations

import math

import numpy as np

_EYE = np.eye(3)


def skew(a: np.ndarray) -> np.ndarray:
    """[a]× for a (..., 3) array: (..., 3, 3), so that skew(a) @ x = a × x."""
    a = np.asarray(a, float)
    z = np.zeros(a.shape[:-1])
    return np.stack([
        np.stack([z, -a[..., 2], a[..., 1]], -1),
        np.stack([a[..., 2], z, -a[..., 0]], -1),
        np.stack([-a[..., 1], a[..., 0], z], -1),
    ], -2)


def rot(a: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Rot(a, θ) by Rodrigues' formula; a (3,) or (n, 3) unit vectors, θ scalar or (n,): (..., 3, 3)."""
    a = np.asarray(a, float)
    theta = np.asarray(theta, float)
    c, s = np.cos(theta)[..., None, None], np.sin(theta)[..., None, None]
    return c * _EYE + s * skew(a) + (1.0 - c) * (a[..., :, None] * a[..., None, :])


def rot_dtheta(a: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """∂Rot(a, θ)/∂θ."""
    a = np.asarray(a, float)
    theta = np.asarray(theta, float)
    c, s = np.cos(theta)[..., None, None], np.sin(theta)[..., None, None]
    return -s * _EYE + c * skew(a) + s * (a[..., :, None] * a[..., None, :])


def rot_daxis_apply(a: np.ndarray, theta: np.ndarray, x: np.ndarray) -> np.ndarray:
    """∂(Rot(a, θ) x)/∂a as (..., 3, 3) (rows: output component, columns: component of a).

    Rot(a,θ)x = x cosθ + sinθ (a × x) + (1 − cosθ) a (a·x), so the derivative is
    −sinθ [x]× + (1 − cosθ)(a xᵀ + (a·x) I).
    """
    a = np.asarray(a, float)
    x = np.asarray(x, float)
    c, s = np.cos(theta)[..., None, None], np.sin(theta)[..., None, None]
    ax = np.sum(a * x, -1)[..., None, None]
    return -s * skew(x) + (1.0 - c) * (a[..., :, None] * x[..., None, :] + ax * _EYE)


def A_x(theta: float) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, s], [0.0, -s, c]])


def A_y(theta: float) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]])


def A_z(theta: float) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])


def dA_x(theta: float) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[0.0, 0.0, 0.0], [0.0, -s, c], [0.0, -c, -s]])


def dA_z(theta: float) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[-s, c, 0.0], [-c, -s, 0.0], [0.0, 0.0, 0.0]])


def fov_rotation(yaw: float, pitch: float, roll: float) -> tuple[np.ndarray, np.ndarray]:
    """M_P^{S_i} = A_z(roll) A_x(pitch) A_z(yaw) and its derivatives (3, 3, 3): d/d(yaw, pitch, roll)."""
    out = fov_rotations(np.array([[yaw, pitch, roll]], float))[0]
    return out[0], out[1:]


def fov_rotations(angles: np.ndarray) -> np.ndarray:
    """:func:`fov_rotation` of G angle triples (G, 3) (yaw, pitch, roll) at once: (G, 4, 3, 3), the
    matrices M_P^{S_i} then their derivatives with respect to yaw, pitch, roll.

    Closed form in scalars: G is the number of FOVs, and for a few 3 × 3 matrices float arithmetic is
    faster than numpy's per-call cost (this runs at every model evaluation).
    """
    out = []
    for yaw, pitch, roll in np.asarray(angles, float).tolist():
        cy, sy, cp, sp = math.cos(yaw), math.sin(yaw), math.cos(pitch), math.sin(pitch)
        cr, sr = math.cos(roll), math.sin(roll)
        x = ((cy, sy, 0.0), (-cp * sy, cp * cy, sp), (sp * sy, -sp * cy, cp))  # A_x(pitch) A_z(yaw)
        x_yaw = ((-sy, cy, 0.0), (-cp * cy, -cp * sy, 0.0), (sp * cy, sp * sy, 0.0))  # A_x(pitch) A_z'(yaw)
        x_pitch = ((0.0, 0.0, 0.0), (sp * sy, -sp * cy, cp), (cp * sy, -cp * cy, -sp))  # A_x'(pitch) A_z(yaw)
        out.append((_z_times(cr, sr, x), _z_times(cr, sr, x_yaw), _z_times(cr, sr, x_pitch), _z_times(-sr, cr, x, False)))
    return np.array(out)


def _z_times(c: float, s: float, m: tuple, keep_z: bool = True) -> tuple:
    """Rows of [[c, s, 0], [−s, c, 0], [0, 0, keep_z]] · m: A_z(θ)·m for (c, s) = (cos θ, sin θ), and
    A_z'(θ)·m for (c, s) = (−sin θ, cos θ) without the z row."""
    (a0, a1, a2), (b0, b1, b2), last = m
    return ((c * a0 + s * b0, c * a1 + s * b1, c * a2 + s * b2), (c * b0 - s * a0, c * b1 - s * a1, c * b2 - s * a2),
            last if keep_z else (0.0, 0.0, 0.0))


def _wrap(a: np.ndarray) -> np.ndarray:
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


def zxz_angles(m: np.ndarray, nominal: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> tuple[float, float, float]:
    """(yaw, pitch, roll) with m = A_z(roll) A_x(pitch) A_z(yaw), the solution closest to ``nominal``.

    Angles are unwrapped onto the branch nearest the nominal ones (so 240° stays 240°, not −120°).
    """
    m = np.asarray(m, float)
    p = float(np.arccos(np.clip(m[2, 2], -1.0, 1.0)))
    best = None
    for pitch in (p, -p):
        sp = np.sin(pitch)
        if abs(sp) < 1e-12:
            raise ValueError("z-x-z angles are singular at pitch 0 or 180 degrees")
        yaw = float(np.arctan2(m[2, 0] / sp, -m[2, 1] / sp))
        roll = float(np.arctan2(m[0, 2] / sp, m[1, 2] / sp))
        cand = np.array([yaw, pitch, roll])
        cand = nominal + _wrap(cand - np.asarray(nominal))
        dist = float(np.sum(_wrap(cand - np.asarray(nominal)) ** 2))
        if best is None or dist < best[0]:
            best = (dist, cand)
    yaw, pitch, roll = best[1]
    return float(yaw), float(pitch), float(roll)


def rotation_vector(r: np.ndarray) -> np.ndarray:
    """The rotation vector δ (rad, axis × angle) of a rotation matrix: r = Rot(δ/|δ|, |δ|), r ≈ I + [δ]× when small."""
    r = np.asarray(r, float)
    s = 0.5 * np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])  # sin θ · axis
    sin, cos = float(np.linalg.norm(s)), 0.5 * (float(np.trace(r)) - 1.0)
    angle = np.arctan2(sin, cos)
    return s * (angle / sin if sin > 1e-300 else 1.0)


def star_vector(alpha: float, beta: float) -> np.ndarray:
    """v = [cos α cos β, sin α cos β, sin β] (docs/conventions.md §3, eq. 5)."""
    return np.array([np.cos(alpha) * np.cos(beta), np.sin(alpha) * np.cos(beta), np.sin(beta)])


def star_angles(v: np.ndarray) -> tuple[float, float]:
    """(α, β) of a direction; α is undefined (returned as 0) exactly at the zenith."""
    v = np.asarray(v, float) / np.linalg.norm(v)
    return float(np.arctan2(v[1], v[0])), float(np.arcsin(np.clip(v[2], -1.0, 1.0)))


def tangent_basis(v_ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors e1, e2 completing v_ref to a right-handed orthonormal frame (e1, e2, v_ref)."""
    v_ref = np.asarray(v_ref, float) / np.linalg.norm(v_ref)
    helper = _EYE[int(np.argmin(np.abs(v_ref)))]
    e1 = np.cross(helper, v_ref)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(v_ref, e1)
