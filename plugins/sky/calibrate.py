"""Sky calibration: one camera model and one attitude per frame, fitted jointly to all matched stars.

Model (docs/conventions.md §8b): ``w = A_k s'`` for the catalogue direction ``s`` (ICRS) of a star in
frame k, ``s'`` = ``s`` with the sky effects applied (:mod:`.effects`; none in the base model), then section
5 unchanged — the camera stage of :class:`metrostand.plugins.multifov.model.MultiFovModel`
(one model module for the lab and the sky; its FOV rotation angles are not used here). Free: the
camera's ``f, x0, y0, q1, q2, p1, p2`` (plus the parameters of camera-stage effects and of sky effects) and three small-rotation components per frame, updated
multiplicatively (``A_k ← Rot(δ_k) A_k``), by Levenberg–Marquardt on the weighted normal equations.

Weights: ``1 / (σ_i² + σ_0²)`` per coordinate, with ``σ_i`` each centroid's uncertainty from the image
pipeline and ``σ_0`` (px) the scatter that it does not explain (atmospheric seeing, PSF shape, catalogue),
set so that χ²/dof = 1; the parameter σ come from the covariance at that weighting. Stars whose normalised
2-D residual has the tail probability of a one-dimensional ``clip`` σ or less (:func:`clip_radius`) are
dropped and the fit repeated. Angular-distance errors: for every pair of stars
of a frame, the angle between their back-projected centroids minus the angle between their apparent
catalogue directions (the pair angles do not depend on the attitude).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from .effects import SkyEffect, apparent
from .identify import FrameMatches

CAMERA_NAMES = ("f", "x0", "y0", "q1", "q2", "p1", "p2")
ARCSEC = np.pi / 180 / 3600


@dataclass
class SkyCamera:
    """The camera stage of the shared multi-FOV model, evaluated for directions w in the camera frame.

    ``effects``: catalogue effects with camera-stage hooks (focal, distortion, image, measure), fitted
    through the model's own hooks; their parameters follow the base names (``<effect>.<name>``).
    """

    pixel_pitch_mm: float
    image_size_px: tuple[int, int]  # (width, height)
    effects: Sequence = ()

    def __post_init__(self) -> None:
        from metrostand.plugins.multifov.model import Geometry, MultiFovModel

        self.model = MultiFovModel(Geometry(self.pixel_pitch_mm, self.image_size_px, (1,)), self.effects)
        layout = self.model.layout
        self.names = list(CAMERA_NAMES) + [k for k, _ in layout.global_specs + layout.fov_specs if "." in k]
        self.columns = np.array([layout.local_index[k] for k in self.names])

    def local(self, values: np.ndarray) -> np.ndarray:
        p = np.array([s.default for s in self.model.layout.specs[: self.model.layout.n_local]], float)
        p[self.columns] = values
        return p

    def project(self, values: np.ndarray, w: np.ndarray, t_s: np.ndarray | None = None
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Centroids (n, 2) px of directions ``w`` (n, 3); derivatives w.r.t. the camera values (n, 2, C) and w (n, 2, 3)."""
        from metrostand.plugins.multifov.model import StageContext, Tangent

        n = len(w)
        t = np.zeros(n) if t_s is None else t_s
        p_local = self.local(values)
        layout, geom = self.model.layout, self.model.geometry
        width = layout.n_local + 3  # one pass: the local parameters' columns, then w's three
        ctx = StageContext(layout, geom, 1, p_local, t, 0.0, True, width=width)
        dw = np.zeros((n, 3, width))
        dw[:, :, layout.n_local:] = np.eye(3)
        uv = self.model.camera(ctx, Tangent(w, dw))
        return uv.value, uv.d[:, :, self.columns], uv.d[:, :, layout.n_local:]

    def without_measurement_effects(self, values: np.ndarray) -> tuple["SkyCamera", np.ndarray]:
        """This camera without its measurement-stage effects (hook ``measure``: errors of the centroiding, not of
        the optics) and its values; ``self`` and ``values`` when it has none."""
        from metrostand.plugins.multifov.model import Effect

        keep = [e for e in self.effects if type(e).measure is Effect.measure]
        if len(keep) == len(self.effects):
            return self, values
        other = SkyCamera(self.pixel_pitch_mm, self.image_size_px, keep)
        by_name = dict(zip(self.names, values))
        return other, np.array([by_name[n] for n in other.names])

    def backproject(self, values: np.ndarray, uv: np.ndarray) -> np.ndarray:
        """Unit directions in the camera frame whose centroid is ``uv`` (n, 2) px."""
        index = self.model.layout.index
        p = self.model.vector()
        for name, v in zip(self.names, values):
            p[index[name] if name in index else index[f"{name}[1]"]] = v
        return self.model.backproject(p, 1, uv)


def _rot(delta: np.ndarray) -> np.ndarray:
    """Active rotation by the rotation vector ``delta`` (rad)."""
    from metrostand.plugins.multifov.rotations import rot

    angle = float(np.linalg.norm(delta))
    return np.eye(3) if angle == 0 else rot(delta / angle, angle)


def _kabsch(w: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Rotation A minimising Σ|w − A s|² (proper, det +1)."""
    u, _, vt = np.linalg.svd(w.T @ s)
    d = np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))])
    return u @ d @ vt


def attitude_angles(a: np.ndarray) -> tuple[float, float, float]:
    """(RA, Dec, roll) in degrees of the boresight (+z of the camera) and of the camera's +v... axis.

    RA/Dec: direction of ``A^T e_z``; roll: angle from celestial north to the camera's −y axis (image
    "up", towards v = 0) measured towards east, in degrees.
    """
    z = a[2]
    ra = float(np.degrees(np.arctan2(z[1], z[0])) % 360)
    dec = float(np.degrees(np.arcsin(np.clip(z[2], -1, 1))))
    north = np.array([0.0, 0.0, 1.0]) - z * z[2]
    north /= np.linalg.norm(north)
    east = np.cross(north, z)
    up = -a[1]
    roll = float(np.degrees(np.arctan2(up @ east, up @ north)))
    return ra, dec, roll


@dataclass
class SkyFit:
    """Result of :func:`fit_sky`. Values/σ of the model (camera, then sky effects) in the units of
    docs/conventions.md §5 and §8b; ``jac`` (2n, P) and ``weighted_residuals`` (2n,) are the fit's
    weighted Jacobian (model free values, then three rotation components per frame) and residuals at the
    solution, rows star by star (u, v), frames in order."""

    names: list[str]
    values: np.ndarray
    sigma: np.ndarray
    correlation: np.ndarray
    frames: list[str]
    attitudes: list[np.ndarray]
    attitude_sigma_arcsec: list[np.ndarray]  # σ of the three small rotations (about the camera axes)
    residuals: list[np.ndarray]  # (n_k, 2) px, kept stars
    kept: list[np.ndarray]  # bool per match of each frame
    sigma0_px: float
    chi2_dof: float
    dof: int
    iterations: int
    chi2: float = 0.0
    free: list[str] = field(default_factory=list)
    jac: np.ndarray | None = None
    weighted_residuals: np.ndarray | None = None
    sky: Sequence[SkyEffect] = ()
    pair_errors_arcsec: list[np.ndarray] = field(default_factory=list)
    pair_noise_var_arcsec2: list[np.ndarray] = field(default_factory=list)  # per pair, from the centroid σ alone
    pair_weights: list[np.ndarray] = field(default_factory=list)  # per pair, 1/arcsec² (:func:`pair_noise`)

    def camera(self) -> dict[str, float]:
        return dict(zip(self.names, self.values.tolist()))

    def residual_rms_px(self) -> float:
        r = np.concatenate(self.residuals)
        return float(np.sqrt(np.mean(np.sum(r**2, axis=1)) / 2))

    def pair_rms_arcsec(self) -> float:
        """Weighted RMS of the pair errors (weights :attr:`pair_weights`, docs/sky.md)."""
        return weighted_rms(self.pair_errors_arcsec, self.pair_weights)

    def noise_floor_pair_rms_arcsec(self) -> float:
        """The pair RMS a perfect model would leave on these stars: their centroid σ alone (same weights)."""
        return weighted_rms(self.pair_noise_var_arcsec2, self.pair_weights, squared=True)

    def pair_weight(self) -> float:
        return float(sum(w.sum() for w in self.pair_weights))


def pooled_pairs(fits: Sequence[SkyFit]) -> tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray]]:
    """The pair errors (arcsec), noise variances (arcsec²) and weights (1/arcsec²) of ``fits``, each a list over
    all their frames (for :func:`weighted_rms`)."""
    return ([a for f in fits for a in f.pair_errors_arcsec], [a for f in fits for a in f.pair_noise_var_arcsec2],
            [a for f in fits for a in f.pair_weights])


def weighted_rms(values: Sequence[np.ndarray], weights: Sequence[np.ndarray], squared: bool = False) -> float:
    """``sqrt(Σ w e² / Σ w)`` over the concatenated arrays (``squared``: the values are e² already); NaN if empty."""
    e, w = np.concatenate(list(values) or [np.zeros(0)]), np.concatenate(list(weights) or [np.zeros(0)])
    if not e.size:
        return float("nan")
    return float(np.sqrt(np.sum(w * (e if squared else e**2)) / np.sum(w)))


def initial_camera(camera: SkyCamera, focal_mm: float, sky: Sequence[SkyEffect] = ()) -> np.ndarray:
    w, h = camera.image_size_px
    values = np.zeros(len(camera.names) + len(sky))
    values[:3] = focal_mm, (w - 1) / 2, (h - 1) / 2
    return values


def apparent_directions(frame: FrameMatches, sky: Sequence[SkyEffect], theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Catalogue directions of a frame's matches with the sky effects at ``theta``, and ∂/∂θ (n, 3, S)."""
    return apparent(frame.s, [e.fields[frame.name] for e in sky], theta)


def fit_sky(frames: Sequence[FrameMatches], camera: SkyCamera, start: np.ndarray, *, sky: Sequence[SkyEffect] = (),
            clip: float = 5.0, max_iter: int = 50, free: Sequence[str] | None = None, sigma0: float | None = None,
            keep: Sequence[np.ndarray] | None = None, pair_sigma0: float | None = None) -> SkyFit:
    """Joint fit over the solved ``frames`` (each needs ≥ 3 matches).

    ``start``: camera values then one value per sky effect; ``free``: names to fit (default all; ``[]``
    fits the attitudes only). ``sigma0`` (px) fixed instead of set for χ²/dof = 1; ``keep`` (per frame)
    fixed instead of clipped at ``clip`` σ; ``pair_sigma0`` (px) the scatter in the pair weights
    (:func:`pair_noise`; None: every pair weighs 1, the plain RMS).
    """
    frames = [f for f in frames if f.ok]
    if not frames:
        raise ValueError("no solved frame to calibrate on")
    names = list(camera.names) + [e.key for e in sky]
    n_cam = len(camera.names)
    free_mask = np.array([free is None or n in free for n in names])
    values = np.asarray(start, float).copy()
    if len(values) != len(names):
        raise ValueError(f"start has {len(values)} values, the model {len(names)} ({', '.join(names)})")
    # start attitudes: Kabsch on back-projections
    attitudes = []
    for f in frames:
        w0 = camera.backproject(values[:n_cam], np.column_stack([f.u, f.v]))
        attitudes.append(_kabsch(w0, apparent_directions(f, sky, values[n_cam:])[0]))
    radius = clip_radius(clip)
    fixed_keep = keep is not None
    keep = [np.asarray(k, bool).copy() for k in keep] if fixed_keep else [np.ones(f.u.size, bool) for f in frames]
    fixed_sigma0 = sigma0 is not None
    sigma0 = float(sigma0) if fixed_sigma0 else 0.0
    c = int(free_mask.sum())
    n_par = c + 3 * len(frames)
    iterations = 0
    from metrostand.plugins.multifov.rotations import skew

    def assemble(values: np.ndarray, attitudes: list[np.ndarray], rows: bool = False) -> tuple:
        """Normal equations (scaled later), gradient, χ² and residuals at the current weighting."""
        A = np.zeros((n_par, n_par))
        g = np.zeros(n_par)
        chi2 = 0.0
        res_all, jrows, rrows = [], [], []
        for k, f in enumerate(frames):
            m = keep[k]
            s, ds = apparent_directions(f, sky, values[n_cam:])
            w = s[m] @ attitudes[k].T
            uv, d_cam, d_w = camera.project(values[:n_cam], w)
            r = np.column_stack([f.u[m], f.v[m]]) - uv
            wt = 1.0 / (f.sigma[m] ** 2 + sigma0**2)
            d_att = -np.einsum("nij,njk->nik", d_w, skew(w))  # w(δ) = Rot(δ) w ≈ w − [w]× δ
            d_sky = np.einsum("nij,jk,nkl->nil", d_w, attitudes[k], ds[m])
            cols = np.r_[np.arange(c), c + 3 * k + np.arange(3)]
            jk = np.concatenate([np.concatenate([d_cam, d_sky], axis=2)[:, :, free_mask], d_att], axis=2)  # (n, 2, c + 3)
            jw = jk * wt[:, None, None]
            A[np.ix_(cols, cols)] += np.einsum("nip,niq->pq", jw, jk)
            g[cols] += np.einsum("nip,ni->p", jw, r)
            chi2 += float(np.sum(wt[:, None] * r**2))
            res_all.append(r)
            if rows:
                full = np.zeros((m.sum(), 2, n_par))
                full[:, :, cols] = jk * np.sqrt(wt)[:, None, None]
                jrows.append(full.reshape(-1, n_par))
                rrows.append((r * np.sqrt(wt)[:, None]).ravel())
        if rows:
            return A, g, chi2, res_all, np.concatenate(jrows), np.concatenate(rrows)
        return A, g, chi2, res_all

    for _round in range(6):
        lam = 1e-3
        A, g, chi2, res_all = assemble(values, attitudes)
        for it in range(max_iter):
            iterations += 1
            d = np.sqrt(np.maximum(np.diag(A), 1e-300))
            As = A / np.outer(d, d)
            step = np.linalg.solve(As + lam * np.eye(n_par), g / d) / d
            v_try = values.copy()
            v_try[free_mask] += step[:c]
            a_try = [_rot(step[c + 3 * k: c + 3 * k + 3]) @ a for k, a in enumerate(attitudes)]
            A2, g2, chi2_try, res_try = assemble(v_try, a_try)
            if chi2_try <= chi2:
                converged = chi2 - chi2_try < 1e-8 * max(chi2, 1.0)
                values, attitudes, A, g, chi2, res_all = v_try, a_try, A2, g2, chi2_try, res_try
                lam = max(lam / 10, 1e-12)
                if converged:
                    break
            else:
                lam *= 10
                if lam > 1e8:
                    break
        n_obs = 2 * sum(int(m.sum()) for m in keep)
        dof = n_obs - n_par
        changed = False
        if not fixed_sigma0:  # σ0 so that χ²/dof = 1 (bisection on the fixed residuals)
            new_sigma0 = _sigma0_for_unit_chi2(np.concatenate([np.sum(r**2, axis=1) for r in res_all]),
                                               np.concatenate([f.sigma[keep[k]] ** 2 for k, f in enumerate(frames)]), dof)
            changed = abs(new_sigma0 - sigma0) > 1e-3 * max(new_sigma0, 1e-6)
            sigma0 = new_sigma0
        if not fixed_keep:  # outliers at the new weighting
            for k, f in enumerate(frames):
                w = apparent_directions(f, sky, values[n_cam:])[0] @ attitudes[k].T
                uv = camera.project(values[:n_cam], w)[0]
                norm = np.hypot(*(np.column_stack([f.u, f.v]) - uv).T) / np.sqrt(f.sigma**2 + sigma0**2)
                new_keep = norm < radius
                changed |= bool(np.any(new_keep != keep[k]))
                keep[k] = new_keep
        if not changed:
            break
    A, g, chi2, res_all, jac, wres = assemble(values, attitudes, rows=True)
    d = np.sqrt(np.maximum(np.diag(A), 1e-300))
    cov = np.linalg.pinv(A / np.outer(d, d), rcond=1e-12) / np.outer(d, d)  # scaled: parameters differ by 1e10
    sig = np.sqrt(np.maximum(np.diag(cov), 0))
    sigma = np.zeros(len(names))
    sigma[free_mask] = sig[:c]
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov[:c, :c] / np.outer(sig[:c], sig[:c])
    fit = SkyFit(names, values, sigma, corr, [f.name for f in frames], attitudes,
                 [sig[c + 3 * k: c + 3 * k + 3] / ARCSEC for k in range(len(frames))], res_all, keep,
                 sigma0, chi2 / dof, dof, iterations, chi2, [n for n, m in zip(names, free_mask) if m], jac, wres, list(sky))
    fit.pair_errors_arcsec = pair_errors(fit, frames, camera)
    fit.pair_noise_var_arcsec2, fit.pair_weights = pair_noise(fit, frames, camera, pair_sigma0)
    return fit


def clip_radius(clip: float) -> float:
    """The normalised 2-D residual |r| / σ beyond which a star is an outlier at ``clip`` σ: the radius whose χ²
    (2 dof) tail probability is that of a one-dimensional ``clip`` σ (two-sided), 5.36 for 5σ (before issue 15
    ``clip`` √2 = 7.07, a tail of 1.4e-11 instead of 5.7e-7)."""
    from scipy.stats import norm

    return float(np.sqrt(-2.0 * np.log(2.0 * norm.sf(clip))))


def _sigma0_for_unit_chi2(r2: np.ndarray, s2: np.ndarray, dof: int) -> float:
    """σ0 (px) with Σ r² / (σ² + σ0²) = dof (0 when the centroid σ alone already give χ²/dof ≤ 1)."""
    def chi2_of(s0: float) -> float:
        return float(np.sum(r2 / (s2 + s0**2))) / dof

    if chi2_of(0.0) <= 1.0:
        return 0.0
    lo, hi = 0.0, 10.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if chi2_of(mid) > 1.0 else (lo, mid)
    return 0.5 * (lo + hi)


def pair_errors(fit: SkyFit, frames: Sequence[FrameMatches], camera: SkyCamera) -> list[np.ndarray]:
    """Per frame: for all pairs a < b of kept stars, back-projected angle minus the angle between their
    apparent catalogue directions (the fit's sky effects applied), arcsec.

    Measurement-stage effects (``centroid_pixel_phase``) are errors of the centroid as a function of the star's
    true position: each centroid is corrected by the effect's shift at the model's *predicted* centroid and
    back-projected through the camera without them — not by inverting the effect at the measured centroid,
    whose noise (σ 0.1–0.2 px for faint stars) would scramble the phase the correction depends on (docs/sky.md).
    """
    out = []
    n_cam = len(camera.names)
    optics, optics_values = camera.without_measurement_effects(fit.values[:n_cam])
    for k, f in enumerate([f for f in frames if f.ok]):
        m = fit.kept[k]
        s = apparent_directions(f, fit.sky, fit.values[n_cam:])[0][m]
        uv = np.column_stack([f.u[m], f.v[m]])
        if optics is not camera:  # predicted centroid (measured − residual) minus its optics-only value
            uv = uv - (uv - fit.residuals[k] - optics.project(optics_values, s @ fit.attitudes[k].T)[0])
        w = optics.backproject(optics_values, uv)
        i, j = np.triu_indices(int(m.sum()), 1)
        measured = np.arccos(np.clip(np.sum(w[i] * w[j], axis=1), -1, 1))
        truth = np.arccos(np.clip(np.sum(s[i] * s[j], axis=1), -1, 1))
        out.append((measured - truth) / ARCSEC)
    return out


def pair_noise(fit: SkyFit, frames: Sequence[FrameMatches], camera: SkyCamera, sigma0: float | None = None
               ) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Per frame, for the pairs of :func:`pair_errors`: the variance (arcsec²) of the angular distance that the
    two centroids' noise alone gives, (s_a σ_a)² + (s_b σ_b)² with σ the centroid σ per coordinate (px) and
    s the local plate scale (arcsec/px, from the back-projection of a one-pixel step at each star through the
    optics: :func:`pair_errors` back-projects without the measurement-stage effects, whose inversion a steep
    S-curve would make ill-conditioned); and the
    pair weight 1 / (s_a² (σ_a² + σ0²) + s_b² (σ_b² + σ0²)) (1/arcsec²), the inverse of the pair's expected
    error variance with the scatter ``sigma0`` (px) that the centroid σ do not explain, so that faint stars do
    not dominate the pair statistics (``sigma0`` None: weight 1)."""
    out, weights = [], []
    optics, optics_values = camera.without_measurement_effects(fit.values[:len(camera.names)])
    for k, f in enumerate([f for f in frames if f.ok]):
        m = fit.kept[k]
        uv = np.column_stack([f.u[m], f.v[m]])
        scale = []
        for step in ((0.5, 0.0), (0.0, 0.5)):
            a = optics.backproject(optics_values, uv + step)
            b = optics.backproject(optics_values, uv - np.asarray(step))
            scale.append(np.arccos(np.clip(np.sum(a * b, 1), -1, 1)) / ARCSEC)
        plate2 = (0.5 * (scale[0] + scale[1])) ** 2
        s2 = plate2 * f.sigma[m] ** 2
        i, j = np.triu_indices(int(m.sum()), 1)
        out.append(s2[i] + s2[j])
        weights.append(np.ones(i.size) if sigma0 is None else 1.0 / (out[-1] + (plate2[i] + plate2[j]) * sigma0**2))
    return out, weights
