"""``axis_nonorthogonality``: turntable axes not perpendicular (docs/conventions.md §8).

Parameters (global, fitted): ``eps_om``, ``eps_mi`` (rad). With the nominal chain (x, y, z):
``a_m = [sin eps_om, cos eps_om, 0]``, ``a_i = [0, sin eps_mi, cos eps_mi]``; for any other nominal
chain the same tilts act in the plane of the two nominal axes: ``a_m = cos eps_om a_m0 + sin eps_om a_o0``,
``a_i = cos eps_mi a_i0 + sin eps_mi a_m0``. No settings.

Observability: while the inner axis stays at one angle per FOV, each FOV's install rotation absorbs
both tilts; inner-axis stations at several angles per FOV reveal them.
"""
from __future__ import annotations

import numpy as np

from metrostand.hooks import ModelExtension
from metrostand.plugins.multifov.model import StageContext, Tangent

from .common import CatalogueEffect, spec


class AxisNonorthogonality(CatalogueEffect):
    id = "axis_nonorthogonality"
    global_params = (spec("eps_om", "rad", 1e-5, "tilt of the middle axis towards the outer axis"),
                     spec("eps_mi", "rad", 1e-5, "tilt of the inner axis towards the middle axis"))
    typical = {"eps_om": (2e-5, 1.5e-4), "eps_mi": (2e-5, 1.5e-4)}
    signed = ("eps_om", "eps_mi")
    reveal = "inner-axis stations at several angles per FOV (inner_stations >= 3)"

    def axes(self, ctx: StageContext, axes: Tangent) -> Tangent:
        eo, em = ctx.param("eps_om", self), ctx.param("eps_mi", self)
        a_o, a_m, a_i = axes.value
        c1, s1, c2, s2 = np.cos(eo.value), np.sin(eo.value), np.cos(em.value), np.sin(em.value)
        value = np.stack([a_o, c1 * a_m + s1 * a_o, c2 * a_i + s2 * a_m])
        d = None
        if ctx.want_d and (axes.d is not None or eo.d is not None):
            d = np.zeros((3, 3, ctx.width)) if axes.d is None else np.array(axes.d, float)
            if axes.d is not None:
                d[1] = c1 * axes.d[1] + s1 * axes.d[0]
                d[2] = c2 * axes.d[2] + s2 * axes.d[1]
            if eo.d is not None:
                d[1] += np.outer(-s1 * a_m + c1 * a_o, eo.d)
                d[2] += np.outer(-s2 * a_i + c2 * a_m, em.d)
        return Tangent(value, d)


EXTENSION = ModelExtension(AxisNonorthogonality.id, AxisNonorthogonality, "turntable axes not perpendicular (eps_om, eps_mi)")
