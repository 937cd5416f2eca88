"""The zenith direction of each frame, estimated from the data and the nominal pointing (site unknown).

The file names give the mount's nominal altitude h_k and azimuth A_k (from north through east); the fitted
attitudes give each boresight b_k (ICRS). With the local sidereal time at the first frame's time LST, the
latitude φ, and the mount's zero offsets δA, δh:

    b_k = cos(h_k + δh) cos(A_k + δA) n + cos(h_k + δh) sin(A_k + δA) e + sin(h_k + δh) z

where z = (cos φ cos L_k, cos φ sin L_k, sin φ) is the zenith, n and e the local north and east, and
L_k = LST + ω⊕ (t_k − t_1) (ω⊕ the sidereal rate). The four unknowns are fitted by least squares to the
boresights' tangent-plane offsets (2 per frame); σ from the covariance scaled by the residual scatter
(the nominal angles are the mount's rounded set points, so that scatter is what sets the σ).
"""
from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime
from typing import Sequence

import numpy as np

SIDEREAL_RATE = 2 * np.pi * 1.00273781191135448 / 86400  # rad/s


@dataclass
class SiteFit:
    """Latitude, LST at ``t_ref`` and the mount offsets (rad) with 1σ; residual rms (deg) of the pointing fit."""

    latitude: float
    lst: float
    d_az: float
    d_alt: float
    sigma: np.ndarray  # of (latitude, lst, d_az, d_alt)
    t_ref: datetime | None
    residual_rms_deg: float
    frames: int

    def zenith(self, time: datetime | None) -> np.ndarray:
        """Zenith unit vector (ICRS) at ``time`` (the reference time when None)."""
        dt = 0.0 if time is None or self.t_ref is None else (time - self.t_ref).total_seconds()
        lst = self.lst + SIDEREAL_RATE * dt
        c = np.cos(self.latitude)
        return np.array([c * np.cos(lst), c * np.sin(lst), np.sin(self.latitude)])

    def zenith_sigma_deg(self) -> float:
        """1σ of the zenith direction (deg, the larger axis: latitude or LST · cos φ)."""
        return float(np.degrees(max(self.sigma[0], self.sigma[1] * np.cos(self.latitude))))

    def to_json(self) -> dict:
        z = self.zenith(None)
        return {"latitude_deg": float(np.degrees(self.latitude)), "latitude_sigma_deg": float(np.degrees(self.sigma[0])),
                "lst_deg": float(np.degrees(self.lst) % 360), "lst_sigma_deg": float(np.degrees(self.sigma[1])),
                "mount_az_offset_deg": float(np.degrees(self.d_az)), "mount_az_offset_sigma_deg": float(np.degrees(self.sigma[2])),
                "mount_alt_offset_deg": float(np.degrees(self.d_alt)), "mount_alt_offset_sigma_deg": float(np.degrees(self.sigma[3])),
                "zenith_ra_deg": float(np.degrees(np.arctan2(z[1], z[0])) % 360), "zenith_dec_deg": float(np.degrees(np.arcsin(z[2]))),
                "zenith_sigma_deg": self.zenith_sigma_deg(), "reference_time": self.t_ref.isoformat() if self.t_ref else None,
                "pointing_residual_rms_deg": self.residual_rms_deg, "frames": self.frames}

    @classmethod
    def from_json(cls, d: dict) -> "SiteFit":
        r = np.radians
        return cls(r(d["latitude_deg"]), r(d["lst_deg"]), r(d["mount_az_offset_deg"]), r(d["mount_alt_offset_deg"]),
                   r(np.array([d["latitude_sigma_deg"], d["lst_sigma_deg"], d["mount_az_offset_sigma_deg"],
                               d["mount_alt_offset_sigma_deg"]])),
                   datetime.fromisoformat(d["reference_time"]) if d.get("reference_time") else None,
                   d["pointing_residual_rms_deg"], d["frames"])


def _predict(x: np.ndarray, alt: np.ndarray, az: np.ndarray, dt: np.ndarray) -> np.ndarray:
    lat, lst, d_az, d_alt = x
    lk = lst + SIDEREAL_RATE * dt
    z = np.column_stack([np.cos(lat) * np.cos(lk), np.cos(lat) * np.sin(lk), np.full_like(lk, np.sin(lat))])
    e = np.column_stack([-np.sin(lk), np.cos(lk), np.zeros_like(lk)])
    n = np.cross(z, e)
    h, a = alt + d_alt, az + d_az
    return (np.cos(h) * np.cos(a))[:, None] * n + (np.cos(h) * np.sin(a))[:, None] * e + np.sin(h)[:, None] * z


def fit_site(boresights: np.ndarray, alt_deg: Sequence[float], az_deg: Sequence[float],
             times: Sequence[datetime | None]) -> SiteFit:
    """Fit (φ, LST, δA, δh) to ≥ 3 boresights (ICRS unit vectors) with their nominal altitude/azimuth."""
    from scipy.optimize import least_squares

    from .identify import tangent_basis

    b = np.asarray(boresights, float)
    if len(b) < 3:
        raise ValueError(f"the zenith needs at least 3 frames with a nominal pointing, got {len(b)}")
    alt, az = np.radians(alt_deg), np.radians(az_deg)
    t_ref = times[0]
    dt = np.array([0.0 if t is None or t_ref is None else (t - t_ref).total_seconds() for t in times])
    bases = [tangent_basis(v)[:2] for v in b]

    def resid(x: np.ndarray) -> np.ndarray:
        p = _predict(x, alt, az, dt)
        return np.concatenate([basis @ pk for basis, pk in zip(bases, p)])

    # a grid of starts over latitude and LST (the problem has local minima far from the truth)
    starts = [np.array([lat, lst, 0.0, 0.0]) for lat in np.radians([-60, -20, 20, 60]) for lst in np.radians(np.arange(0, 360, 30))]
    best = min((least_squares(resid, x0, method="lm") for x0 in starts), key=lambda r: r.cost)
    r = best.fun
    dof = max(len(r) - 4, 1)
    s2 = float(r @ r) / dof
    cov = np.linalg.pinv(best.jac.T @ best.jac) * s2
    x = best.x
    return SiteFit(float(x[0]), float(x[1] % (2 * np.pi)), float((x[2] + np.pi) % (2 * np.pi) - np.pi), float(x[3]),
                   np.sqrt(np.diag(cov)), t_ref, float(np.degrees(np.sqrt(np.mean(r**2) * 2))), len(b))
