"""Robust background map and noise of a detector frame.

The frame is cut into square cells; each cell's sky level is its sigma-clipped median and its noise the
clipped scatter of adjacent-pixel differences (:func:`difference_variance`; the MAD of integer samples
would be quantised in steps of 0.74 ADU of σ). The cell grid is median-filtered (3 × 3, against cells that a bright
star or a glow dominates) and interpolated bicubically to full resolution. Units: ADU.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

MAD_TO_SIGMA = 1.482602218505602  # σ of a Gaussian = 1.4826 · MAD
QUANTISATION_SIGMA = 12**-0.5  # ADU: the noise floor of integer samples


@dataclass(frozen=True)
class Background:
    """``level`` and ``noise`` maps (ADU, per pixel, shape of the frame); ``noise_rms`` their median."""

    level: np.ndarray
    noise: np.ndarray
    cell_px: int

    @property
    def noise_rms(self) -> float:
        return float(np.median(self.noise))


def _middle(sorted_: np.ndarray, lo: np.ndarray, count: np.ndarray) -> np.ndarray:
    """Median of ``sorted_[..., lo:lo+count]`` along the last axis (NaN where count is 0)."""
    last = sorted_.shape[-1] - 1
    a = np.take_along_axis(sorted_, np.clip(lo + (count - 1) // 2, 0, last)[..., None], -1)[..., 0]
    b = np.take_along_axis(sorted_, np.clip(lo + count // 2, 0, last)[..., None], -1)[..., 0]
    return np.where(count > 0, 0.5 * (a + b), np.nan)


def _clipped_cells(cells: np.ndarray, clip: float, iterations: int) -> np.ndarray:
    """Sigma-clipped median over the last axis (NaN = excluded; the clip's σ from the MAD).

    Sorting once makes every clipped set a contiguous index range [lo, hi) of the sorted values.
    """
    s = np.sort(cells, axis=-1)  # NaN sort last
    lo = np.zeros(s.shape[:-1], np.int64)
    hi = np.isfinite(s).sum(axis=-1)
    index = np.arange(s.shape[-1])
    for _ in range(iterations):
        med = _middle(s, lo, hi - lo)
        dev = np.abs(s - med[..., None])
        dev[(index < lo[..., None]) | (index >= hi[..., None]) | np.isnan(dev)] = np.inf
        dev.sort(axis=-1)
        sig = MAD_TO_SIGMA * _middle(dev, np.zeros_like(lo), hi - lo)
        band = clip * np.maximum(sig, 1e-12)
        with np.errstate(invalid="ignore"):
            lo = (s < (med - band)[..., None]).sum(axis=-1)
            hi = (s <= (med + band)[..., None]).sum(axis=-1)
    return _middle(s, lo, hi - lo)


def difference_variance(cells: np.ndarray, clip: float = 4.0) -> tuple[np.ndarray, np.ndarray]:
    """Pixel variance (ADU²) per cell of ``cells`` (..., rows, columns; NaN = excluded) from the differences of
    horizontally adjacent pixels: half their variance, clipped at ``clip`` σ (σ from their MAD) against stars
    and hot pixels and corrected for the clip. A smooth gradient across the cell cancels, and unlike the MAD
    of integer samples (a multiple of 0.5 ADU) it is not quantised. Also the number of differences used."""
    from scipy.stats import norm

    diff = (cells[..., 1:] - cells[..., :-1]).reshape(cells.shape[:-2] + (-1,))
    med = np.nanmedian(diff, axis=-1)
    sig = MAD_TO_SIGMA * np.nanmedian(np.abs(diff - med[..., None]), axis=-1)
    with np.errstate(invalid="ignore"):
        use = np.abs(diff - med[..., None]) < clip * np.maximum(sig, 0.5)[..., None]
    count = use.sum(axis=-1)
    mean = np.where(use, diff, 0).sum(axis=-1) / np.maximum(count, 1)
    var = np.where(use, (diff - mean[..., None]) ** 2, 0).sum(axis=-1) / np.maximum(count - 1, 1)
    truncated = 1 - 2 * clip * norm.pdf(clip) / (2 * norm.cdf(clip) - 1)  # variance of a unit Gaussian cut at ±clip
    return np.where(count > 1, var / truncated / 2, np.nan), count


def estimate_background(data: np.ndarray, cell_px: int = 32, clip: float = 3.0, iterations: int = 3,
                        exclude: np.ndarray | None = None) -> Background:
    """Background level and noise maps of ``data`` (ADU); ``exclude`` marks pixels to ignore (saturated, bad).

    Cells with too few valid pixels (under a quarter) take the median of their neighbours.
    """
    import cv2
    from scipy.ndimage import generic_filter, median_filter

    h, w = data.shape
    ny, nx = -(-h // cell_px), -(-w // cell_px)
    padded = np.full((ny * cell_px, nx * cell_px), np.nan)
    padded[:h, :w] = data
    if exclude is not None:
        padded[:h, :w][exclude] = np.nan
    cells = padded.reshape(ny, cell_px, nx, cell_px).transpose(0, 2, 1, 3).reshape(ny, nx, -1)
    valid = np.isfinite(cells).sum(axis=-1)
    level = _clipped_cells(cells, clip, iterations)
    noise = np.sqrt(difference_variance(cells.reshape(ny, nx, cell_px, cell_px))[0])
    sparse = valid < cell_px * cell_px // 4
    if sparse.all():
        raise ValueError("no cell has enough valid pixels for a background estimate")
    meshes = []
    for mesh in (level, noise):
        mesh = np.where(sparse, np.nan, mesh)
        if np.isnan(mesh).any():
            fill = generic_filter(mesh, np.nanmedian, size=3, mode="nearest")
            mesh = np.where(np.isnan(mesh), fill, mesh)
            mesh = np.where(np.isnan(mesh), np.nanmedian(mesh), mesh)
        mesh = median_filter(mesh, size=3, mode="nearest")
        full = cv2.resize(mesh.astype(np.float32), (nx * cell_px, ny * cell_px), interpolation=cv2.INTER_CUBIC)
        meshes.append(full[:h, :w].astype(np.float64))
    return Background(meshes[0], np.maximum(meshes[1], QUANTISATION_SIGMA), cell_px)
