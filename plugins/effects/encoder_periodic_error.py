"""``encoder_periodic_error``: cyclic error of one axis' angle encoder or gear (docs/conventions.md §8).

``θ_true = θ_reported + amplitude · sin(2π θ_reported / period + phase)`` on one axis.

Settings (fixed, not fitted): ``axis`` ∈ {outer, middle, inner}, ``period_deg`` (the diagnosis finds it
with a periodogram of the residuals against that axis' angle). Fitted: ``amplitude`` (rad), ``phase``
(rad). (amplitude, phase) and (−amplitude, phase + π) are the same error; reports normalise to
amplitude ≥ 0, phase in [−π, π). At amplitude 0 the phase is undetermined, so fits start from a
linear estimate of both (the diagnosis' period scan).
"""
from __future__ import annotations

import numpy as np

from metrostand.hooks import ModelExtension
from metrostand.plugins.multifov.model import StageContext, Tangent

from .common import CatalogueEffect, spec

AXES = ("outer", "middle", "inner")


class EncoderPeriodicError(CatalogueEffect):
    id = "encoder_periodic_error"
    global_params = (spec("amplitude", "rad", 1e-6, "amplitude of the cyclic angle error"),
                     spec("phase", "rad", 0.1, "phase of the cyclic angle error"))
    settings_names = ("axis", "period_deg")
    typical = {"amplitude": (2.5e-6, 1.5e-5), "phase": (-np.pi, np.pi)}
    reveal = "a sweep covering several periods of the error on that axis (inner axis: many stations)"

    def __init__(self, **settings: object) -> None:
        settings.setdefault("axis", "outer")
        settings.setdefault("period_deg", 360.0)
        super().__init__(**settings)
        if self.settings["axis"] not in AXES:
            raise ValueError(f"effect {self.id}: axis must be one of {', '.join(AXES)}, got {self.settings['axis']!r}")
        if not float(self.settings["period_deg"]) > 0:  # type: ignore[arg-type]
            raise ValueError(f"effect {self.id}: period_deg must be > 0")
        self.k = AXES.index(str(self.settings["axis"]))
        self.omega = 2 * np.pi / np.deg2rad(float(self.settings["period_deg"]))  # type: ignore[arg-type]

    def angles(self, ctx: StageContext, theta: Tangent) -> Tangent:
        amp, ph = ctx.param("amplitude", self), ctx.param("phase", self)
        x = self.omega * theta.value[:, self.k] + ph.value
        s, c = np.sin(x), np.cos(x)
        value = np.array(theta.value, float)
        value[:, self.k] += amp.value * s
        d = None
        if ctx.want_d and (theta.d is not None or amp.d is not None):
            d = np.zeros(theta.value.shape + (ctx.width,)) if theta.d is None else np.array(theta.d, float)
            if theta.d is not None:
                d[:, self.k] *= (1.0 + amp.value * self.omega * c)[:, None]
            if amp.d is not None:
                d[:, self.k] += s[:, None] * amp.d + (amp.value * c)[:, None] * ph.d
        return Tangent(value, d)


def normalise(amplitude: float, phase: float) -> tuple[float, float]:
    """The equivalent (amplitude ≥ 0, phase in [−π, π))."""
    if amplitude < 0:
        amplitude, phase = -amplitude, phase + np.pi
    return float(amplitude), float((phase + np.pi) % (2 * np.pi) - np.pi)


EXTENSION = ModelExtension(EncoderPeriodicError.id, EncoderPeriodicError,
                           "cyclic encoder/gear error of one axis (settings axis, period_deg; fitted amplitude, phase)")
