"""Simulated outfield star observations of a multi-FOV sensor, with the atmosphere's and the catalogue's errors.

The sensor stands with its central axis (P's z) vertical, as the paper's prototype (boresights 50° from
the zenith); each frame is taken at a random sidereal time and azimuth, i.e. a random body attitude B_j
(ICRS → P) with the zenith at Bⱼᵀ e_z. Per FOV and frame, stars fill the image uniformly (random
catalogue-like directions). What each star goes through, in order (magnitudes in :class:`SkyErrors`):

1. catalogue: the processing knows ``s_cat`` = true direction + Gaussian error (position and
   proper-motion residual at the frame's epoch);
2. refraction (truth): the standard formula with its cubic term, R0 from the night's pressure and
   temperature, scattered per star by the star's colour (effective wavelength);
3. turbulence: per FOV and frame a common image motion (tip-tilt), plus a per-star part (the lines of
   sight of stars degrees apart cross different turbulent cells);
4. the true camera and single-exposure centroid noise.

The processing corrects refraction with section 8b's formula and the standard R0 (no weather data).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from metrostand.plugins.multifov import rotations as rz
from metrostand.plugins.multifov.model import MultiFovModel

from .atmosphere import ARCSEC, MAS, R0_STANDARD, perturb, refract, refraction_constant
from .sky_model import SkyStructureModel, attitude_correction

CONE_RAD = np.deg2rad(7.6)  # candidate stars are drawn within this radius of a boresight (covers a 10° × 10° FOV's corners)


@dataclass(frozen=True)
class SkyErrors:
    """Outfield conditions of one campaign (angles in arcsec unless the name says otherwise).

    ``atmosphere`` False: a vacuum (no refraction, no turbulence, nothing to correct).
    """

    frames: int = 20  # sky frames (epochs), each seen by all FOVs
    stars_per_fov: int = 30
    centroid_sigma_px: float = 0.05  # single exposure
    atmosphere: bool = True
    pressure_hpa: tuple[float, float] = (1010.0, 8.0)  # mean, σ (site near sea level, weather)
    temperature_c: tuple[float, float] = (-10.0, 30.0)  # night temperature, uniform range (seasons)
    r0_assumed_arcsec: float = R0_STANDARD / ARCSEC  # the processing's standard atmosphere
    colour_sigma: float = 0.002  # relative per-star scatter of R0 (effective wavelength 0.58-0.72 µm)
    jitter_common_arcsec: float = 0.5  # per FOV and frame, per axis, at the zenith (∝ sec^½ z)
    jitter_star_arcsec: float = 0.3  # per star, per axis, at the zenith (∝ sec^½ z)
    catalogue_mas: float = 30.0  # per star, per axis
    start_attitude_deg: float = 0.05  # error of the plate solutions the fit starts from
    image_margin_px: float = 10.0

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass
class SkyData:
    """Simulated sky frames. Rows sorted by frame: ``frame``, ``fov``, ``s_pred`` (the processing's apparent
    direction of the catalogue star, ICRS), ``uv_px`` measured; ``attitude`` true B_j, ``start`` plate-solve
    starts, ``zenith`` (frames, 3) ICRS; ``conditions`` the night's atmosphere."""

    frame: np.ndarray
    fov: np.ndarray
    s_pred: np.ndarray
    uv_px: np.ndarray
    attitude: np.ndarray
    start: np.ndarray
    zenith: np.ndarray
    conditions: dict[str, float] = field(default_factory=dict)


def random_rotations(n: int, rng: np.random.Generator) -> np.ndarray:
    """n rotation matrices uniform on SO(3) (normalised Gaussian quaternions)."""
    q = rng.standard_normal((n, 4))
    w, x, y, z = (q / np.linalg.norm(q, axis=1, keepdims=True)).T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def _cone(axis: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """n directions uniform within CONE_RAD of ``axis``."""
    e1, e2 = rz.tangent_basis(axis)
    cos_t = 1.0 - rng.random(n) * (1.0 - np.cos(CONE_RAD))
    sin_t = np.sqrt(1.0 - cos_t ** 2)
    phi = 2 * np.pi * rng.random(n)
    return cos_t[:, None] * axis + sin_t[:, None] * (np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2)


def simulate_sky(camera: MultiFovModel, p_true: np.ndarray, errors: SkyErrors, rng: np.random.Generator) -> SkyData:
    """Sky frames of the sensor ``camera``/``p_true`` (the project's model and the true parameter vector)."""
    ids = camera.geometry.fov_ids
    m_true = {k: camera.fov_rotation(p_true, k) for k in ids}
    pressure = float(rng.normal(*errors.pressure_hpa))
    temperature = float(rng.uniform(*errors.temperature_c))
    r0 = refraction_constant(pressure, temperature) if errors.atmosphere else 0.0
    attitude = random_rotations(errors.frames, rng)
    zenith = attitude[:, 2, :]  # Bⱼᵀ e_z
    n_cand = 4 * errors.stars_per_fov + 20
    frame, fov, s_cat, s_app = [], [], [], []
    for j, b in enumerate(attitude):
        for k in ids:
            bore = m_true[k][2] @ b  # (M B)ᵀ e_z
            s = _cone(bore, n_cand, rng)
            cat = perturb(s, errors.catalogue_mas * MAS, rng)
            if errors.atmosphere:
                sec_z = 1.0 / float(bore @ zenith[j])
                colour = 1.0 + errors.colour_sigma * rng.standard_normal(n_cand)
                s = refract(s, zenith[j], r0 * colour, cubic=True)
                e1, e2 = rz.tangent_basis(bore)
                omega = errors.jitter_common_arcsec * ARCSEC * np.sqrt(sec_z) * (rng.standard_normal() * e1 + rng.standard_normal() * e2)
                s = s + np.cross(omega, s)
                s = perturb(s / np.linalg.norm(s, axis=1, keepdims=True), errors.jitter_star_arcsec * ARCSEC * np.sqrt(sec_z), rng)
            frame.append(np.full(n_cand, j))
            fov.append(np.full(n_cand, k))
            s_cat.append(cat)
            s_app.append(s)
    frame, fov, s_cat, s_app = (np.concatenate(a) for a in (frame, fov, s_cat, s_app))
    truth = SkyStructureModel(camera, p_true, m_true[ids[0]], attitude, frame, fov, s_app)
    structure = {k: tuple(rz.zxz_angles(m_true[k], _fov_angles(camera, p_true, k))) for k in ids[1:]}
    uv, _ = truth.predict(truth.vector(structure), truth.observations())
    uv = uv + errors.centroid_sigma_px * rng.standard_normal(uv.shape)
    w, h = camera.geometry.image_size_px
    mg = errors.image_margin_px
    inside = (uv[:, 0] >= mg) & (uv[:, 0] <= w - mg) & (uv[:, 1] >= mg) & (uv[:, 1] <= h - mg)
    keep = np.zeros(len(uv), bool)
    for j in range(errors.frames):
        for k in ids:
            idx = np.flatnonzero(inside & (frame == j) & (fov == k))[:errors.stars_per_fov]
            keep[idx] = True
    s_pred = refract(s_cat[keep], zenith[frame[keep]], errors.r0_assumed_arcsec * ARCSEC) if errors.atmosphere else s_cat[keep]
    err = rng.standard_normal((errors.frames, 3)) * np.deg2rad(errors.start_attitude_deg)
    start = np.stack([attitude_correction(e)[0] @ b for e, b in zip(err, attitude)])
    cond = {"pressure_hpa": pressure, "temperature_c": temperature, "r0_true_arcsec": r0 / ARCSEC,
            "r0_assumed_arcsec": errors.r0_assumed_arcsec if errors.atmosphere else 0.0}
    return SkyData(frame[keep], fov[keep], s_pred, uv[keep], attitude, start, zenith, cond)


def _fov_angles(model: MultiFovModel, p: np.ndarray, k: int) -> tuple[float, float, float]:
    v = model.fov_values(p, k)
    return v["yaw"], v["pitch"], v["roll"]


def fit_structure(camera: MultiFovModel, p_camera: np.ndarray, sky: SkyData, sigma_px: float,
                  start_structure: dict[int, tuple[float, float, float]]) -> tuple[SkyStructureModel, Any]:
    """Least squares of the per-frame attitudes and M_P^{S_k} (k ≥ 2) to the sky centroids, the camera's
    intrinsics held at ``p_camera`` and M_P^{S_1} at the rotation ``p_camera`` holds for FOV 1.

    Returns the sky model and the estimator's :class:`FitResult` (its ``p`` in the model's layout).
    """
    from metrostand.plugins.multifov.estimator import fit

    ids = camera.geometry.fov_ids
    model = SkyStructureModel(camera, p_camera, camera.fov_rotation(p_camera, ids[0]), sky.start, sky.frame, sky.fov, sky.s_pred)
    obs = model.observations(sky.uv_px, sigma_px)
    res = fit(model, obs, model.vector(start_structure), np.ones(model.layout.size, bool))
    return model, res
