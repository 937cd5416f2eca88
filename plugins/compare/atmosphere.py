"""What the sky does to a star direction, and what the processing assumes (docs/conventions.md §8b).

All directions are unit vectors (ICRS, or any frame in which the zenith ``z`` is given); angles in rad.

Refraction lifts a star of true altitude h towards the zenith by

    R(h) = R0 cot h + R3 cot³ h          (truth: the standard formula with its cubic term)
    R(h) = R0 cot h                      (section 8b: what the processing corrects with)

with R0 = 16.27″ · P[hPa] / (273.15 + T[°C]) (58.2″ at 1013.25 hPa, 10 °C) and R3 = −0.00115 R0
(Smart, *Textbook on Spherical Astronomy*, §59; Green, *Spherical Astronomy* (1985) ch. 4:
R = 58.294″ tan z − 0.0668″ tan³ z).
"""
from __future__ import annotations

import numpy as np

ARCSEC = np.pi / (180.0 * 3600.0)
MAS = ARCSEC / 1000.0
R0_PER_HPA_KELVIN = 16.27 * ARCSEC  # rad · K / hPa
R0_STANDARD = 58.3 * ARCSEC  # the "standard atmosphere" a processing without weather data assumes
CUBIC_OVER_R0 = -0.0668 / 58.294


def refraction_constant(pressure_hpa: float, temperature_c: float) -> float:
    """R0 (rad) of dry air at the given pressure and temperature."""
    return R0_PER_HPA_KELVIN * pressure_hpa / (273.15 + temperature_c)


def refract(s: np.ndarray, zenith: np.ndarray, r0: np.ndarray | float, cubic: bool = False) -> np.ndarray:
    """Apparent directions (n, 3) of true directions ``s`` (n, 3): each turned towards ``zenith`` by R(h).

    ``r0`` scalar or per star (n,); ``cubic`` adds the R3 cot³ h term of the standard formula.
    """
    s = np.asarray(s, float)
    z = np.broadcast_to(np.asarray(zenith, float), s.shape)
    sin_h = np.sum(s * z, axis=-1)
    up = z - sin_h[:, None] * s  # towards the zenith, length cos h
    cos_h = np.linalg.norm(up, axis=-1)
    cot = cos_h / sin_h
    r = np.asarray(r0) * cot
    if cubic:
        r = r + np.asarray(r0) * CUBIC_OVER_R0 * cot ** 3
    return np.cos(r)[:, None] * s + np.sin(r)[:, None] * up / cos_h[:, None]


def perturb(s: np.ndarray, sigma: np.ndarray | float, rng: np.random.Generator) -> np.ndarray:
    """Directions ``s`` (n, 3) moved by isotropic Gaussian errors of ``sigma`` (rad, per tangent axis)."""
    sigma = np.asarray(sigma, float)
    out = s + (sigma[..., None] if sigma.ndim else sigma) * rng.standard_normal(s.shape)
    return out / np.linalg.norm(out, axis=-1, keepdims=True)
