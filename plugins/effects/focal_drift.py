"""``focal_drift``: thermal drift of the focal length during the run (docs/conventions.md §8).

Per FOV, fitted: ``kappa`` (mm/s): ``f(t) = f + kappa · (t − t0)``, t0 the first frame of that FOV.

No settings; t0 is the model's ``StageContext.t0_fov`` (``Observations.t0_fov`` when given, so that a
subset of the data set keeps the data set's t0).
"""
from __future__ import annotations


from metrostand.hooks import ModelExtension
from metrostand.plugins.multifov.model import StageContext, Tangent, t_add

from .common import CatalogueEffect, spec


class FocalDrift(CatalogueEffect):
    id = "focal_drift"
    fov_params = (spec("kappa", "mm/s", 1e-8, "rate of change of the focal length"),)
    typical = {"kappa": (3e-7, 3e-6)}  # 1–10 µm per hour
    signed = ("kappa",)
    reveal = "a shuffled point order or revisits of early points at the end of each FOV's sweep"

    def focal(self, ctx: StageContext, f: Tangent) -> Tangent:
        kappa = ctx.param("kappa", self)
        dt = ctx.t_s - ctx.t0_fov
        d = None if kappa.d is None else dt[:, None] * kappa.d
        return Tangent(f.value + kappa.value * dt, t_add(f.d, d))


EXTENSION = ModelExtension(FocalDrift.id, FocalDrift, "linear drift of each FOV's focal length in time (per FOV kappa)")
