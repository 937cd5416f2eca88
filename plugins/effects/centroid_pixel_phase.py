"""``centroid_pixel_phase``: systematic centroid error against sub-pixel position (docs/conventions.md §8).

Global, fitted: ``amp_u``, ``amp_v`` (px): ``u_meas = u + amp_u sin(2π frac(u))``, likewise v. No settings.
(sin(2π frac(u)) = sin(2πu), so the error is smooth in u and its derivative is 1 + 2π amp_u cos(2πu).)
"""
from __future__ import annotations

import numpy as np

from metrostand.hooks import ModelExtension
from metrostand.plugins.multifov.model import StageContext, Tangent

from .common import CatalogueEffect, spec


class CentroidPixelPhase(CatalogueEffect):
    id = "centroid_pixel_phase"
    global_params = (spec("amp_u", "px", 1e-3, "S-curve amplitude in u"),
                     spec("amp_v", "px", 1e-3, "S-curve amplitude in v"))
    typical = {"amp_u": (0.004, 0.03), "amp_v": (0.004, 0.03)}
    signed = ("amp_u", "amp_v")
    reveal = "star positions spread over the sub-pixel phase (a grid step that is not a whole number of pixels)"

    def measure(self, ctx: StageContext, uv: Tangent) -> Tangent:
        au, av = ctx.param("amp_u", self), ctx.param("amp_v", self)
        amp = np.array([au.value, av.value], float)
        x = 2 * np.pi * (uv.value - np.floor(uv.value))
        s = np.sin(x)
        d = None
        if ctx.want_d:
            if uv.d is not None:
                d = uv.d * (1.0 + 2 * np.pi * amp * np.cos(x))[:, :, None]
            if au.d is not None:
                d = np.zeros(uv.value.shape + (ctx.width,)) if d is None else d
                d[:, 0] += s[:, 0, None] * au.d
                d[:, 1] += s[:, 1, None] * av.d
        return Tangent(uv.value + amp * s, d)


EXTENSION = ModelExtension(CentroidPixelPhase.id, CentroidPixelPhase, "centroid S-curve against sub-pixel phase (amp_u, amp_v)")
