"""Star centroids and their uncertainties, two methods.

- :func:`weighted_centroid`: intensity-weighted centroid (first moment) of the background-subtracted
  pixels in each source's grown footprint, with its uncertainty by linear error propagation of the
  pixel noise.
- :func:`psf_fit`: least-squares fit of a pixel-integrated axis-aligned Gaussian PSF plus a local
  background offset to a square stamp around each source (batched Levenberg–Marquardt, all stars at once);
  the PSF is integrated over each pixel with erf differences, saturated and bad pixels get zero weight.
  Widths free per star (the uncertainty then the fit's covariance, inflated by √χ²_red when the model fits
  worse than the noise allows) or fixed to the frame's PSF shape (the uncertainty the Cramér–Rao bound).

Noise model per pixel (ADU²): ``noise² + max(signal, 0) / gain`` with ``gain`` in e⁻/ADU; ``gain=None``
leaves out the shot noise of the star itself (background-limited). Pixel coordinates: centre of the
top-left pixel at (0, 0), u along columns, v along rows.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SQRT2 = np.sqrt(2.0)


def _pixel_variance(signal: np.ndarray, noise: np.ndarray, gain: float | None) -> np.ndarray:
    var = noise**2
    return var if gain is None else var + np.maximum(signal, 0.0) / gain


def crlb_sigma(flux: np.ndarray, psf_sigma: np.ndarray, noise: np.ndarray, gain: float | None = None) -> np.ndarray:
    """Cramér–Rao bound of one centroid coordinate (px) for a Gaussian PSF of σ ``psf_sigma`` (px).

    ``σ² = s²/(F·g) + 8π s⁴ b²/F²`` with ``s² = psf_sigma² + 1/12`` (pixel integration), ``F`` the flux
    (ADU), ``b`` the per-pixel noise (ADU) and ``g`` the gain (e⁻/ADU; ``None``: background term only).
    """
    s2 = np.asarray(psf_sigma, float) ** 2 + 1.0 / 12.0
    flux = np.asarray(flux, float)
    var = 8.0 * np.pi * s2**2 * np.asarray(noise, float) ** 2 / flux**2
    if gain is not None:
        var = var + s2 / (flux * gain)
    return np.sqrt(var)


@dataclass(frozen=True)
class Centroids:
    """Per-source centroids (px), their 1-σ uncertainties (px) and flux (ADU above background).

    ``width`` is the PSF's σ (px) where the method measures it (second moment, or the geometric mean of the
fitted σ_u, σ_v), ``ok`` False
    where the method failed (then u, v are NaN), ``chi2_red`` the fit's reduced χ² (NaN for moments).
    """

    u: np.ndarray
    v: np.ndarray
    sigma_u: np.ndarray
    sigma_v: np.ndarray
    flux: np.ndarray
    width: np.ndarray
    ok: np.ndarray
    chi2_red: np.ndarray
    width_uv: np.ndarray | None = None  # (N, 2) σ_u, σ_v (px) where the method fits them


def weighted_centroid(residual: np.ndarray, labels: np.ndarray, noise: np.ndarray,
                      gain: float | None = None) -> Centroids:
    """First moments of ``residual`` (ADU above background) over each label of ``labels`` (1..n)."""
    n = int(labels.max())
    vv, uu = np.nonzero(labels)
    ll = labels[vv, uu]
    r = residual[vv, uu]
    flux = np.bincount(ll, r, n + 1)[1:]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.bincount(ll, r * uu, n + 1)[1:] / flux
        v = np.bincount(ll, r * vv, n + 1)[1:] / flux
        du, dv = uu - u[ll - 1], vv - v[ll - 1]
        var = _pixel_variance(r, noise[vv, uu], gain)
        su = np.sqrt(np.bincount(ll, du**2 * var, n + 1)[1:]) / np.abs(flux)
        sv = np.sqrt(np.bincount(ll, dv**2 * var, n + 1)[1:]) / np.abs(flux)
        m2 = (np.bincount(ll, r * (du**2 + dv**2), n + 1)[1:] / flux) / 2.0 - 1.0 / 12.0
    width = np.sqrt(np.maximum(m2, 0.0))
    ok = np.isfinite(u) & np.isfinite(v) & (flux > 0)
    nan = np.full(n, np.nan)
    return Centroids(np.where(ok, u, np.nan), np.where(ok, v, np.nan), su, sv, flux, width, ok, nan)


def pixel_integrated_gaussian(centre: np.ndarray, sigma: np.ndarray, grid: np.ndarray) -> tuple[np.ndarray, ...]:
    """1-D pixel-integrated unit Gaussian and its derivatives.

    ``centre``, ``sigma`` shape (N,), ``grid`` (N, k) pixel-centre coordinates. Returns ``E`` (N, k), the
    fraction of a unit Gaussian falling in each pixel [g - 0.5, g + 0.5], and ``dE/dcentre``, ``dE/dsigma``.
    """
    from scipy.special import erf

    c, s = centre[:, None], sigma[:, None]
    t_hi = (grid + 0.5 - c) / (SQRT2 * s)
    t_lo = (grid - 0.5 - c) / (SQRT2 * s)
    e = 0.5 * (erf(t_hi) - erf(t_lo))
    g_hi, g_lo = np.exp(-(t_hi**2)), np.exp(-(t_lo**2))
    de_dc = -(g_hi - g_lo) / (np.sqrt(2.0 * np.pi) * s)
    de_ds = -(t_hi * g_hi - t_lo * g_lo) / (np.sqrt(np.pi) * s)
    return e, de_dc, de_ds


def _stamps(data: np.ndarray, cu: np.ndarray, cv: np.ndarray, half: int) -> tuple[np.ndarray, ...]:
    """(N, k, k) stamps of ``data`` centred on integer pixels (cu, cv); ``inside`` False off the frame."""
    h, w = data.shape
    off = np.arange(-half, half + 1)
    gu = cu[:, None] + off  # (N, k) columns
    gv = cv[:, None] + off  # (N, k) rows
    inside = ((gv >= 0) & (gv < h))[:, :, None] & ((gu >= 0) & (gu < w))[:, None, :]
    vals = data[np.clip(gv, 0, h - 1)[:, :, None], np.clip(gu, 0, w - 1)[:, None, :]]
    return vals, inside, gu.astype(float), gv.astype(float)


def psf_fit(residual: np.ndarray, noise: np.ndarray, u0: np.ndarray, v0: np.ndarray, flux0: np.ndarray,
            width0: float | np.ndarray = 0.8, half: int = 4, bad: np.ndarray | None = None,
            gain: float | None = None, iterations: int = 30, max_shift_px: float = 2.0,
            widths: str = "circular") -> Centroids:
    """Fit ``B + F · E(u; σ_u) E(v; σ_v)`` (pixel-integrated axis-aligned Gaussian, plus offset B) around each
    start (u0, v0).

    ``residual``/``noise`` ADU maps, ``bad`` a mask of pixels to ignore (saturated, hot). Parameters per
    star: F (ADU), u, v (px), σ_u, σ_v (px), B (ADU); ``width0`` scalar, (N,) or (N, 2) start widths;
    ``widths``: ``"circular"`` (σ_u = σ_v fitted), ``"elliptical"`` (both fitted) or ``"fixed"`` (held at
    ``width0``: one PSF shape per frame, :mod:`.psf_field`). With fitted widths σ is the
    covariance inflated by √max(1, χ²_red); with fixed widths it is the Cramér–Rao bound at the fitted
    parameters (inverse Fisher matrix of the noise model, shot noise included when ``gain`` is given). A
    fit fails (``ok`` False) when it does not converge, moves more than ``max_shift_px`` from its start, ends
    with a width outside 0.2 .. 3·half px, or with a centroid σ not below the PSF's width (no position
    information: a stamp mostly masked).
    """
    n = u0.size
    if n == 0:
        e = np.zeros(0)
        return Centroids(e, e, e, e, e, e, np.zeros(0, bool), e, np.zeros((0, 2)))
    cu, cv = np.round(u0).astype(int), np.round(v0).astype(int)
    z, inside, gu, gv = _stamps(residual, cu, cv, half)
    nz = _stamps(noise, cu, cv, half)[0]
    weight = inside.astype(float)
    if bad is not None:
        weight *= ~_stamps(bad, cu, cv, half)[0]
    start = np.broadcast_to(np.asarray(width0, float).reshape(-1, 1) if np.ndim(width0) == 1 else width0, (n, 2))
    p = np.column_stack([np.maximum(flux0, 1.0), u0, v0, start, np.zeros(n)])
    free = {"circular": [0, 1, 2, 3, 5], "elliptical": [0, 1, 2, 3, 4, 5], "fixed": [0, 1, 2, 5]}[widths]
    fit_width, circular = widths != "fixed", widths == "circular"
    k = len(free)
    moving = [i for i, c in enumerate(free) if c in (1, 2, 3, 4)]  # converged when position and widths stop moving

    def evaluate(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ex, dex_du, dex_ds = pixel_integrated_gaussian(p[:, 1], p[:, 3], gu)
        ey, dey_dv, dey_ds = pixel_integrated_gaussian(p[:, 2], p[:, 4], gv)
        f = p[:, 0, None, None]
        psf = ey[:, :, None] * ex[:, None, :]
        model = p[:, 5, None, None] + f * psf
        j = np.stack([psf, f * ey[:, :, None] * dex_du[:, None, :], f * dey_dv[:, :, None] * ex[:, None, :],
                      f * ey[:, :, None] * dex_ds[:, None, :], f * dey_ds[:, :, None] * ex[:, None, :],
                      np.ones_like(psf)], axis=-1)
        if circular:  # one σ for both axes: its derivative is the sum of the two
            j[..., 3] += j[..., 4]
        return model, j[..., free]

    def chi2(model: np.ndarray, w: np.ndarray) -> np.ndarray:
        return np.einsum("nij,nij->n", w, (z - model) ** 2)

    lam = np.full(n, 1e-3)
    model, j = evaluate(p)
    w = weight / _pixel_variance(model, nz, gain)
    c2 = chi2(model, w)
    converged = np.zeros(n, bool)
    for _ in range(iterations):
        jtw = j * w[..., None]
        a = np.einsum("nijp,nijq->npq", jtw, j)
        g = np.einsum("nijp,nij->np", jtw, z - model)
        diag = np.einsum("npp->np", a)
        a_damped = a + lam[:, None, None] * diag[:, :, None] * np.eye(k)
        step = np.linalg.solve(a_damped + 1e-12 * np.eye(k), g[..., None])[..., 0]
        trial = p.copy()
        trial[:, free] += step
        if circular:
            trial[:, 4] = trial[:, 3]
        trial[:, 3:5] = np.clip(trial[:, 3:5], 0.15, 3.0 * half)
        t_model, t_j = evaluate(trial)
        t_c2 = chi2(t_model, w)
        better = t_c2 <= c2
        small = np.all(np.abs(step[:, moving]) < 1e-5, axis=1)
        converged |= better & small
        p = np.where(better[:, None], trial, p)
        model = np.where(better[:, None, None], t_model, model)
        j = np.where(better[:, None, None, None], t_j, j)
        c2 = np.where(better, t_c2, c2)
        lam = np.where(better, lam * 0.3, lam * 10.0)
        w = weight / _pixel_variance(model, nz, gain)
        if converged.all():
            break

    jtw = j * w[..., None]
    a = np.einsum("nijp,nijq->npq", jtw, j)
    dof = np.maximum(weight.sum(axis=(1, 2)) - k, 1)
    chi2_red = c2 / dof
    ok = np.isfinite(p).all(axis=1) & (np.hypot(p[:, 1] - u0, p[:, 2] - v0) <= max_shift_px)
    ok &= np.all((p[:, 3:5] > 0.2) & (p[:, 3:5] < 3.0 * half), axis=1) & (p[:, 0] > 0) & (np.abs(np.linalg.det(a)) > 0)
    cov = np.full((n, k, k), np.nan)
    cov[ok] = np.linalg.inv(a[ok])
    scale = np.sqrt(np.maximum(chi2_red, 1.0)) if fit_width else 1.0
    with np.errstate(invalid="ignore"):
        su = np.sqrt(cov[:, 1, 1]) * scale
        sv = np.sqrt(cov[:, 2, 2]) * scale
    width = np.sqrt(p[:, 3] * p[:, 4])
    ok &= np.isfinite(su) & np.isfinite(sv) & (np.maximum(su, sv) < width)  # else no position information
    u = np.where(ok, p[:, 1], np.nan)
    v = np.where(ok, p[:, 2], np.nan)
    return Centroids(u, v, su, sv, p[:, 0], width, ok, chi2_red, p[:, 3:5].copy())
