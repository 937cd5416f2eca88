"""``outliers``: gross centroid errors on a few frames (docs/conventions.md §8).

Not a model term of the fit: the diagnosis fits it as a *mode*, a robust loss (``fit_options``) whose
result names the rejected observations (their indices are the effect's "parameters"). For simulation
the effect adds gross errors to a pseudo-random share of frames, chosen from each frame's time so that
the prediction is a function of the observation alone.

Settings: ``fraction`` (share of frames hit, default 0.002), ``magnitude_px`` (size of the error,
default 3), ``seed`` (default 0). No fitted parameters.
"""
from __future__ import annotations

import numpy as np

from metrostand.hooks import ModelExtension
from metrostand.plugins.multifov.model import StageContext, Tangent

from .common import CatalogueEffect


def _hash01(t_s: np.ndarray, seed: int, salt: int) -> np.ndarray:
    """Uniform [0, 1) numbers from frame times (µs resolution): a deterministic splitmix64 hash."""
    x = (np.round(np.asarray(t_s, float) * 1e6).astype(np.int64).view(np.uint64)
         + np.uint64(seed * 0x9E3779B97F4A7C15 % 2**64) + np.uint64(salt))
    with np.errstate(over="ignore"):
        x = (x ^ (x >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        x = (x ^ (x >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        x = x ^ (x >> np.uint64(31))
    return (x >> np.uint64(11)).astype(float) / float(2**53)


class Outliers(CatalogueEffect):
    id = "outliers"
    settings_names = ("fraction", "magnitude_px", "seed")
    fit_options = {"loss": "soft_l1"}
    reveal = "more frames per point (a robust mean rejects single-frame errors)"

    def __init__(self, **settings: object) -> None:
        settings.setdefault("fraction", 0.002)
        settings.setdefault("magnitude_px", 3.0)
        settings.setdefault("seed", 0)
        super().__init__(**settings)

    def hits(self, t_s: np.ndarray) -> np.ndarray:
        """Which frames (by time) carry a gross error."""
        return _hash01(t_s, int(self.settings["seed"]), 1) < float(self.settings["fraction"])  # type: ignore[arg-type]

    def measure(self, ctx: StageContext, uv: Tangent) -> Tangent:
        hit = self.hits(ctx.t_s)
        if not hit.any():
            return uv
        ang = 2 * np.pi * _hash01(ctx.t_s, int(self.settings["seed"]), 2)  # type: ignore[arg-type]
        err = float(self.settings["magnitude_px"]) * np.stack([np.cos(ang), np.sin(ang)], -1)  # type: ignore[arg-type]
        return Tangent(uv.value + hit[:, None] * err, uv.d)


EXTENSION = ModelExtension(Outliers.id, Outliers, "gross errors on a few frames; fitted as a robust-loss mode that names the rejected points")
