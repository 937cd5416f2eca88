"""A compact analytic ephemeris: the Earth's barycentric velocity (for annual stellar aberration).

Earth = Earth–Moon barycentre (EMB) about the Sun + the Sun about the solar-system barycentre − the
Earth's motion about the EMB:

- EMB, Jupiter, Saturn, Uranus, Neptune: Keplerian mean elements with linear rates (Standish, JPL
  "Approximate positions of the major planets", table for 1800–2050, J2000 ecliptic and equinox);
- the Sun's barycentric velocity: −Σ μ_p v_p / (1 + Σ μ_p) over those four planets (μ = mass / Sun's);
- the Moon: mean lunar longitude, anomaly and argument of latitude with the largest periodic term of
  each of longitude, latitude and distance (Meeus ch. 47); the Earth moves by −μ_M/(1 + μ_M) of it.

Velocities are central differences of the positions; the ecliptic is rotated to ICRS (equatorial) by the
J2000 obliquity. Checked against ERFA's ``epv00`` (tests/test_sky_effects.py): about 2e-5 relative.
"""
from __future__ import annotations

from datetime import datetime, timezone

import numpy as np

C_AU_PER_DAY = 299792.458 * 86400 / 149597870.7
OBLIQUITY_J2000 = np.deg2rad(84381.406 / 3600)
TT_MINUS_UTC_S = 69.184  # 2017-01-01 .. at least 2024: 37 leap seconds + 32.184 s
# a (AU), e, I (deg), L (deg), long. perihelion (deg), long. node (deg); then their rates per Julian century
ELEMENTS = {
    "emb": ((1.00000261, 0.01671123, -0.00001531, 100.46457166, 102.93768193, 0.0),
            (0.00000562, -0.00004392, -0.01294668, 35999.37244981, 0.32327364, 0.0)),
    "jupiter": ((5.20288700, 0.04838624, 1.30439695, 34.39644051, 14.72847983, 100.47390909),
                (-0.00011607, -0.00013253, -0.00183714, 3034.74612775, 0.21252668, 0.20469106)),
    "saturn": ((9.53667594, 0.05386179, 2.48599187, 49.95424423, 92.59887831, 113.66242448),
               (-0.00125060, -0.00050991, 0.00193609, 1222.49362201, -0.41897216, -0.28867794)),
    "uranus": ((19.18916464, 0.04725744, 0.77263783, 313.23810451, 170.95427630, 74.01692503),
               (-0.00196176, -0.00004397, -0.00242939, 428.48202785, 0.40805281, 0.04240589)),
    "neptune": ((30.06992276, 0.00859048, 1.77004347, -55.12002969, 44.96476227, 131.78422574),
                (0.00026291, 0.00005105, 0.00035372, 218.45945325, -0.32241464, -0.00508664)),
}
MASS_RATIO = {"jupiter": 1 / 1047.3486, "saturn": 1 / 3497.898, "uranus": 1 / 22902.98, "neptune": 1 / 19412.24}
MOON_EARTH = 1 / 81.30057


def julian_date_tt(time: datetime) -> float:
    """JD (TT) of a UTC time (a naive datetime is taken as UTC)."""
    if time.tzinfo is not None:
        time = time.astimezone(timezone.utc).replace(tzinfo=None)
    return 2440587.5 + (time - datetime(1970, 1, 1)).total_seconds() / 86400 + TT_MINUS_UTC_S / 86400


def julian_year(jd: float) -> float:
    return 2000.0 + (jd - 2451545.0) / 365.25


def _kepler(jd: float, name: str) -> np.ndarray:
    """Heliocentric position (AU), J2000 ecliptic."""
    el, rate = ELEMENTS[name]
    t = (jd - 2451545.0) / 36525
    a, e, inc, lon, peri, node = (x + r * t for x, r in zip(el, rate))
    inc, node = np.deg2rad(inc), np.deg2rad(node)
    w = np.deg2rad(peri) - node
    m = np.deg2rad((lon - peri + 180) % 360 - 180)
    ecc = m + e * np.sin(m)
    for _ in range(8):
        ecc -= (ecc - e * np.sin(ecc) - m) / (1 - e * np.cos(ecc))
    xp, yp = a * (np.cos(ecc) - e), a * np.sqrt(1 - e * e) * np.sin(ecc)
    cw, sw, cn, sn, ci, si = np.cos(w), np.sin(w), np.cos(node), np.sin(node), np.cos(inc), np.sin(inc)
    return np.array([(cw * cn - sw * sn * ci) * xp + (-sw * cn - cw * sn * ci) * yp,
                     (cw * sn + sw * cn * ci) * xp + (-sw * sn + cw * cn * ci) * yp,
                     sw * si * xp + cw * si * yp])


def _moon(jd: float) -> np.ndarray:
    """Geocentric position of the Moon (AU), ecliptic (of date: the precession since J2000 is ignored)."""
    t = (jd - 2451545.0) / 36525
    lon = np.deg2rad(218.3164477 + 481267.88123421 * t)
    anom = np.deg2rad(134.9633964 + 477198.8675055 * t)
    arg = np.deg2rad(93.2720950 + 483202.0175233 * t)
    lam = lon + np.deg2rad(6.288774) * np.sin(anom)
    beta = np.deg2rad(5.128122) * np.sin(arg)
    r = (385000.56 - 20905.355 * np.cos(anom)) / 149597870.7
    return r * np.array([np.cos(beta) * np.cos(lam), np.cos(beta) * np.sin(lam), np.sin(beta)])


def _earth_barycentric_ecliptic(jd: float) -> np.ndarray:
    mu = sum(MASS_RATIO.values())
    sun = -sum(MASS_RATIO[p] * _kepler(jd, p) for p in MASS_RATIO) / (1 + mu)
    return _kepler(jd, "emb") + sun - MOON_EARTH / (1 + MOON_EARTH) * _moon(jd)


def ecliptic_to_icrs(v: np.ndarray) -> np.ndarray:
    c, s = np.cos(OBLIQUITY_J2000), np.sin(OBLIQUITY_J2000)
    return np.array([v[0], c * v[1] - s * v[2], s * v[1] + c * v[2]])


def earth_barycentric_velocity(jd_tt: float, step_days: float = 0.01) -> np.ndarray:
    """The Earth's barycentric velocity (AU/day, ICRS axes) at JD ``jd_tt`` (TT)."""
    d = _earth_barycentric_ecliptic(jd_tt + step_days) - _earth_barycentric_ecliptic(jd_tt - step_days)
    return ecliptic_to_icrs(d / (2 * step_days))


def aberration_beta(time: datetime) -> np.ndarray:
    """v/c (dimensionless, ICRS) of the geocentre at a UTC time: the annual-aberration vector."""
    return earth_barycentric_velocity(julian_date_tt(time)) / C_AU_PER_DAY
