"""Centroid accuracy of the pipeline on simulated frames with a known truth.

Stars of one flux on a grid, at sub-pixel positions spread evenly over the pixel phase, are rendered
with a pixel-integrated Gaussian PSF on a flat background with Gaussian noise (and shot noise if a gain
is given), quantised like the real frames, and measured by the full pipeline (background, detection,
both centroids). Per method and flux it reports the error RMS, the mean reported σ, the pull spread
(error / reported σ), the Cramér–Rao bound and the pixel-phase bias: the amplitude of the S-curve
``e_u = amp_u · sin(2π frac(u))`` of docs/conventions.md §8 (``centroid_pixel_phase``), fitted by
least squares with its σ. Pixels, ADU.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Sequence

import numpy as np

from .centroid import crlb_sigma
from .pipeline import METHODS, PipelineConfig, StarTable, measure
from .simulate import noisy_frame, render_stars

GOLDEN = (np.sqrt(5.0) - 1.0) / 2.0


@dataclass(frozen=True)
class FrameStatistics:
    """What the accuracy study copies from real frames: PSF σ (px), background and noise (ADU), fluxes."""

    psf_sigma_px: float
    background_adu: float
    noise_adu: float
    flux_quantiles_adu: tuple[float, ...]  # 10, 50, 90 % of the usable sources' PSF-fit flux


def frame_statistics(tables: Sequence[StarTable], snr_min: float = 10.0) -> FrameStatistics:
    """Medians over frames of the PSF width (sources above ``snr_min``), background level and noise."""
    widths, fluxes = [], []
    for t in tables:
        ok = t.usable("psf") & (t.snr > snr_min) & ~t.saturated
        widths.append(t.psf.width[ok])
        fluxes.append(t.psf.flux[t.usable("psf")])
    flux = np.concatenate(fluxes)
    return FrameStatistics(float(np.median(np.concatenate(widths))),
                           float(np.median([np.median(t.background.level) for t in tables])),
                           float(np.median([t.background.noise_rms for t in tables])),
                           tuple(float(q) for q in np.quantile(flux, [0.1, 0.5, 0.9])))


@dataclass(frozen=True)
class AccuracyRow:
    method: str
    flux_adu: float
    snr: float  # median pipeline SNR of the stars
    detected: float  # fraction of the stars found and usable
    rms_px: float  # per coordinate, u and v pooled
    bias_px: float  # mean error, u and v pooled
    sigma_reported_px: float  # median reported σ per coordinate
    pull_std: float  # std of error / reported σ
    crlb_px: float
    phase_amp_px: float  # S-curve amplitude amp (u and v pooled), e = amp · sin(2π frac)
    phase_amp_sigma_px: float
    phase_curve_px: tuple[float, ...]  # mean error in bins of frac(u) (pooled with v), bin centres 0.05 .. 0.95

    def as_dict(self) -> dict:
        return asdict(self)


def star_grid(shape: tuple[int, int], spacing_px: int, margin_px: int = 12) -> tuple[np.ndarray, np.ndarray]:
    """Star positions on a grid, sub-pixel offsets spread evenly over [-0.5, 0.5) in u and v (golden-ratio sequence)."""
    gv, gu = np.mgrid[margin_px:shape[0] - margin_px:spacing_px, margin_px:shape[1] - margin_px:spacing_px]
    k = np.arange(gu.size)
    du = (k * GOLDEN) % 1.0 - 0.5
    dv = (k * GOLDEN**2 + 0.5 / gu.size) % 1.0 - 0.5
    return gu.ravel() + du, gv.ravel() + dv


def phase_fit(frac: np.ndarray, err: np.ndarray, bins: int = 10) -> tuple[float, float, tuple[float, ...]]:
    """Least-squares S-curve amplitude of ``err ≈ amp sin(2π frac) + c`` with its σ, and the binned curve."""
    d = np.column_stack([np.sin(2 * np.pi * frac), np.ones_like(frac)])
    coef, *_ = np.linalg.lstsq(d, err, rcond=None)
    res = err - d @ coef
    cov = np.linalg.inv(d.T @ d) * (res @ res) / max(len(err) - 2, 1)
    idx = np.minimum((frac * bins).astype(int), bins - 1)
    curve = tuple(float(np.mean(err[idx == b])) if np.any(idx == b) else float("nan") for b in range(bins))
    return float(coef[0]), float(np.sqrt(cov[0, 0])), curve


def centroid_accuracy(stats: FrameStatistics, fluxes: Sequence[float], shape: tuple[int, int] = (512, 512),
                      spacing_px: int = 16, gain: float | None = None, seed: int = 0,
                      config: PipelineConfig = PipelineConfig()) -> list[AccuracyRow]:
    """Measure both centroid methods on one simulated frame per flux (ADU); see the module docstring."""
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(seed)
    u, v = star_grid(shape, spacing_px)
    rows = []
    for flux in fluxes:
        signal = render_stars(shape, u, v, np.full(u.size, float(flux)), stats.psf_sigma_px)
        noise = stats.noise_adu if gain is None else np.sqrt(max(stats.noise_adu**2 - stats.background_adu / gain, 0.0))
        im = noisy_frame(signal, stats.background_adu, noise, gain, rng, name=f"sim flux {flux:g}")
        table = measure(im, config=config)
        bound = float(crlb_sigma(flux, stats.psf_sigma_px, stats.noise_adu, gain))
        for method in METHODS:
            c = table.centroids(method)
            ok = table.usable(method)
            d, j = cKDTree(np.column_stack([u, v])).query(np.column_stack([c.u[ok], c.v[ok]]))
            near = d < 1.5
            j = j[near]
            eu, ev = c.u[ok][near] - u[j], c.v[ok][near] - v[j]
            su, sv = c.sigma_u[ok][near], c.sigma_v[ok][near]
            err = np.r_[eu, ev]
            frac = np.r_[u[j] % 1.0, v[j] % 1.0]
            amp, amp_sigma, curve = phase_fit(frac, err)
            rows.append(AccuracyRow(method, float(flux), float(np.median(table.snr[ok][near])), float(np.unique(j).size / u.size),
                                    float(np.sqrt(np.mean(err**2))), float(np.mean(err)), float(np.median(np.r_[su, sv])),
                                    float(np.std(err / np.r_[su, sv])), bound, amp, amp_sigma, curve))
    return rows


def markdown_table(rows: Sequence[AccuracyRow]) -> str:
    head = ("| method | flux ADU | SNR | found | RMS px | bias px | reported σ px | pull std | CRLB px "
            "| phase amp px |\n|---|---|---|---|---|---|---|---|---|---|")
    lines = [head] + [
        f"| {r.method} | {r.flux_adu:.0f} | {r.snr:.0f} | {r.detected:.2f} | {r.rms_px:.4f} | {r.bias_px:+.4f} "
        f"| {r.sigma_reported_px:.4f} | {r.pull_std:.2f} | {r.crlb_px:.4f} | {r.phase_amp_px:+.4f} ± {r.phase_amp_sigma_px:.4f} |"
        for r in rows]
    return "\n".join(lines)
