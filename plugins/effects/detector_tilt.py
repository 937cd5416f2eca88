"""``detector_tilt``: detector plane not perpendicular to the optical axis (docs/conventions.md §8).

Per FOV, fitted: ``tau_x``, ``tau_y`` (rad). OpenCV's tilted-sensor model (``CALIB_TILTED_MODEL``):
``H = computeTiltProjectionMatrix(tau_x, tau_y)`` = ProjZ · R_Y(tau_y) · R_X(tau_x) with
``R_X = [[1,0,0],[0,c,s],[0,−s,c]]``, ``R_Y = [[c,0,−s],[0,1,0],[s,0,c]]`` and
``ProjZ = [[R22, 0, −R02], [0, R22, −R12], [0, 0, 1]]`` of R = R_Y R_X; with
``n = [(x_r+g_x)/f, (y_r+g_y)/f, 1]``, ``[a, b, c] = H n``, ``u = x0 + f (a/c)/s``, ``v = y0 + f (b/c)/s``.
No settings. Replaces the base model's image map (the ``image`` hook).
"""
from __future__ import annotations

import numpy as np

from metrostand.hooks import ModelExtension
from metrostand.plugins.multifov.model import StageContext, Tangent

from .common import CatalogueEffect, spec


def tilt_matrix(tau_x: float, tau_y: float) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV's tilt projection matrix H (3, 3) and its derivatives (2, 3, 3) by (tau_x, tau_y)."""
    cx, sx, cy, sy = np.cos(tau_x), np.sin(tau_x), np.cos(tau_y), np.sin(tau_y)
    rx = np.array([[1, 0, 0], [0, cx, sx], [0, -sx, cx]])
    ry = np.array([[cy, 0, -sy], [0, 1, 0], [sy, 0, cy]])
    drx = np.array([[0, 0, 0], [0, -sx, cx], [0, -cx, -sx]])
    dry = np.array([[-sy, 0, -cy], [0, 0, 0], [cy, 0, -sy]])

    def proj(r: np.ndarray) -> np.ndarray:
        return np.array([[r[2, 2], 0, -r[0, 2]], [0, r[2, 2], -r[1, 2]], [0, 0, 0]])

    r = ry @ rx
    pz = proj(r) + np.diag([0.0, 0.0, 1.0])
    dr = (ry @ drx, dry @ rx)
    return pz @ r, np.stack([proj(k) @ r + pz @ k for k in dr])


class DetectorTilt(CatalogueEffect):
    id = "detector_tilt"
    fov_params = (spec("tau_x", "rad", 1e-4, "detector tilt about x (OpenCV tauX)"),
                  spec("tau_y", "rad", 1e-4, "detector tilt about y (OpenCV tauY)"))
    typical = {"tau_x": (1.5e-3, 6e-3), "tau_y": (1.5e-3, 6e-3)}
    signed = ("tau_x", "tau_y")
    reveal = "stars nearer the FOV's edges (a wider grid); the tilt's quadratic part mimics p1, p2"

    def image(self, ctx: StageContext, xd: Tangent, f: Tangent) -> Tangent:
        li, s = ctx.layout.local_index, ctx.geometry.pixel_pitch_mm
        tx, ty = ctx.param("tau_x", self), ctx.param("tau_y", self)
        h, dh = tilt_matrix(float(tx.value), float(ty.value))
        fv = f.value[:, None]
        nvec = np.concatenate([xd.value / fv, np.ones((ctx.n, 1))], 1)
        abc = nvec @ h.T
        ratio = abc[:, :2] / abc[:, 2:3]
        pp = np.array([ctx.p_local[li["x0"]], ctx.p_local[li["y0"]]])
        uv = pp + fv * ratio / s
        d = None
        if ctx.want_d:
            dn = np.zeros((ctx.n, 3, ctx.width))
            if xd.d is not None:
                dn[:, :2] = xd.d / fv[:, :, None]
            if f.d is not None:
                dn[:, :2] -= (xd.value / fv**2)[:, :, None] * f.d[:, None, :]
            dabc = np.einsum("ij,njl->nil", h, dn)
            if tx.d is not None:
                dabc += np.einsum("kij,nj,kl->nil", dh, nvec, np.stack([tx.d, ty.d]))
            c = abc[:, 2:3, None]
            dratio = (dabc[:, :2] - ratio[:, :, None] * dabc[:, 2:3]) / c
            d = fv[:, :, None] * dratio / s
            if f.d is not None:
                d += (ratio / s)[:, :, None] * f.d[:, None, :]
            if ctx.param_d:
                d[:, 0, li["x0"]] += 1.0
                d[:, 1, li["y0"]] += 1.0
        return Tangent(uv, d)


EXTENSION = ModelExtension(DetectorTilt.id, DetectorTilt, "detector tilted against the optical axis, OpenCV tilted-sensor model (per FOV tau_x, tau_y)")
