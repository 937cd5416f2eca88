"""``star_simulator_drift``: the star simulator's direction drifts during the run (docs/conventions.md §8).

Global, fitted: ``alpha_rate``, ``beta_rate`` (rad/s): ``α(t) = α + alpha_rate · t``, ``β(t) = β + beta_rate · t``,
with (α, β) of the (fitted) star direction and t in s from the start of the run. No settings.

At the zenith (β = ±90°) α is undefined: alpha_rate then turns the star about T's z-axis, which
leaves it in place (no effect at all, and an effect ∝ cos β near the zenith), and the direction in
which beta_rate moves the star follows α, which is ill-conditioned there (∂α/∂v ∝ 1/cos β). The
prediction stays finite: exactly at the zenith α = 0 (as ``rotations.star_angles``). Fits keep
alpha_rate fixed at 0 when the star is within :data:`ZENITH_FIXED_DEG` of the zenith.
"""
from __future__ import annotations

import numpy as np

from metrostand.hooks import ModelExtension
from metrostand.plugins.multifov.model import StageContext, Tangent

from .common import CatalogueEffect, spec

ZENITH_FIXED_DEG = 3.0


class StarSimulatorDrift(CatalogueEffect):
    id = "star_simulator_drift"
    global_params = (spec("alpha_rate", "rad/s", 1e-10, "rate of the star simulator's azimuth"),
                     spec("beta_rate", "rad/s", 1e-10, "rate of the star simulator's elevation"))
    typical = {"alpha_rate": (5e-10, 5e-9), "beta_rate": (5e-10, 5e-9)}
    signed = ("alpha_rate", "beta_rate")
    reveal = "revisits of early points late in the run, or a shuffled point order"

    def fit_keys(self, layout, geometry) -> list[str]:  # noqa: ANN001
        keys = self.keys(layout)
        if abs(geometry.star_ref[2]) > np.cos(np.deg2rad(ZENITH_FIXED_DEG)):
            keys.remove(f"{self.id}.alpha_rate")
        return keys

    def star(self, ctx: StageContext, v: Tangent) -> Tangent:
        ar, br = ctx.param("alpha_rate", self), ctx.param("beta_rate", self)
        vv = v.value
        rho2 = vv[:, 0] ** 2 + vv[:, 1] ** 2
        alpha = np.arctan2(vv[:, 1], vv[:, 0])
        beta = np.arctan2(vv[:, 2], np.sqrt(rho2))
        t = ctx.t_s
        a1, b1 = alpha + ar.value * t, beta + br.value * t
        ca, sa, cb, sb = np.cos(a1), np.sin(a1), np.cos(b1), np.sin(b1)
        value = np.stack([ca * cb, sa * cb, sb], -1)
        d = None
        if ctx.want_d:
            dv_da = np.stack([-sa * cb, ca * cb, np.zeros_like(cb)], -1)
            dv_db = np.stack([-ca * sb, -sa * sb, cb], -1)
            d = np.zeros(value.shape + (ctx.width,))
            if v.d is not None:
                safe = rho2 > 1e-24
                rho = np.sqrt(rho2)
                dalpha = np.where(safe[:, None], (vv[:, 0, None] * v.d[:, 1] - vv[:, 1, None] * v.d[:, 0])
                                  / np.where(safe, rho2, 1.0)[:, None], 0.0)
                norm2 = rho2 + vv[:, 2] ** 2
                dbeta = (rho2[:, None] * v.d[:, 2] - vv[:, 2, None] * (vv[:, 0, None] * v.d[:, 0] + vv[:, 1, None] * v.d[:, 1])) \
                    / (np.where(safe, rho, 1.0) * norm2)[:, None]
                d += dv_da[:, :, None] * dalpha[:, None, :] + dv_db[:, :, None] * dbeta[:, None, :]
            if ar.d is not None:
                d += (dv_da * t[:, None])[:, :, None] * ar.d + (dv_db * t[:, None])[:, :, None] * br.d
        return Tangent(value, d)


EXTENSION = ModelExtension(StarSimulatorDrift.id, StarSimulatorDrift, "linear drift of the star simulator's direction (alpha_rate, beta_rate)")
