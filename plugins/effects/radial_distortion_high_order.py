"""``radial_distortion_high_order``: lens distortion beyond r⁴ (docs/conventions.md §8).

Per FOV, fitted: ``q3`` (mm⁻⁶), adding ``x_r q3 r⁶``, ``y_r q3 r⁶`` to g_x, g_y. No settings.
"""
from __future__ import annotations

import numpy as np

from metrostand.hooks import ModelExtension
from metrostand.plugins.multifov.model import StageContext, Tangent, t_add

from .common import CatalogueEffect, spec


class RadialDistortionHighOrder(CatalogueEffect):
    id = "radial_distortion_high_order"
    fov_params = (spec("q3", "mm^-6", 1e-11, "third-order radial distortion"),)
    typical = {"q3": (8e-9, 3e-8)}
    signed = ("q3",)
    reveal = "stars nearer the FOV's corners (a wider grid)"

    def distortion(self, ctx: StageContext, xr: Tangent, g: Tangent) -> Tangent:
        q3 = ctx.param("q3", self)
        x, y = xr.value[:, 0], xr.value[:, 1]
        r2 = x * x + y * y
        r4, r6 = r2 * r2, r2 * r2 * r2
        term = np.stack([x * r6, y * r6], -1)
        d = None
        if ctx.want_d:
            if xr.d is not None:
                jxx, jxy, jyy = r6 + 6 * x * x * r4, 6 * x * y * r4, r6 + 6 * y * y * r4
                jac = np.stack([np.stack([jxx, jxy], -1), np.stack([jxy, jyy], -1)], -2)
                d = float(q3.value) * (jac @ xr.d)
            if q3.d is not None:
                d = t_add(d, term[:, :, None] * q3.d)
        return Tangent(g.value + q3.value * term, t_add(g.d, d))


EXTENSION = ModelExtension(RadialDistortionHighOrder.id, RadialDistortionHighOrder, "radial lens distortion of order r^6 (per FOV q3)")
