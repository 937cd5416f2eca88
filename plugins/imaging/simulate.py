"""Synthetic star frames with a known truth: pixel-integrated Gaussian PSFs on a background, with noise.

For the simulated star sensor's image mode and for measuring the pipeline's centroid accuracy. Units:
pixels (centre of the top-left pixel at (0, 0)), ADU, e⁻/ADU.
"""
from __future__ import annotations

import numpy as np

from .centroid import pixel_integrated_gaussian
from .image import Image


def render_stars(shape: tuple[int, int], u: np.ndarray, v: np.ndarray, flux: np.ndarray, psf_sigma: float,
                 half: int | None = None) -> np.ndarray:
    """Noise-free image (ADU) of point sources of total ``flux`` (ADU) at (u, v), each a Gaussian of
    σ ``psf_sigma`` (px) integrated over every pixel within ``half`` px of its centre (default 6σ)."""
    h, w = shape
    u, v, flux = (np.atleast_1d(np.asarray(a, float)) for a in (u, v, flux))
    half = half if half is not None else max(3, int(np.ceil(6 * psf_sigma)))
    off = np.arange(-half, half + 1)
    gu = np.round(u).astype(int)[:, None] + off
    gv = np.round(v).astype(int)[:, None] + off
    sig = np.full(u.size, float(psf_sigma))
    ex = pixel_integrated_gaussian(u, sig, gu.astype(float))[0]
    ey = pixel_integrated_gaussian(v, sig, gv.astype(float))[0]
    stamp = flux[:, None, None] * ey[:, :, None] * ex[:, None, :]
    rows = np.broadcast_to(gv[:, :, None], stamp.shape)
    cols = np.broadcast_to(gu[:, None, :], stamp.shape)
    inside = (rows >= 0) & (rows < h) & (cols >= 0) & (cols < w)
    out = np.zeros(shape)
    np.add.at(out, (rows[inside], cols[inside]), stamp[inside])
    return out


def noisy_frame(signal: np.ndarray, background: float | np.ndarray, read_noise: float, gain: float | None,
                rng: np.random.Generator, bits: int = 12, name: str = "simulated") -> Image:
    """Quantised frame: Poisson shot noise of signal + background (``gain`` e⁻/ADU; None: no shot noise),
    Gaussian read noise (ADU), rounding and clipping to ``bits``."""
    mean = signal + background
    if gain is not None:
        mean = rng.poisson(np.maximum(mean, 0.0) * gain) / gain
    frame = np.clip(np.round(mean + rng.normal(0.0, read_noise, signal.shape)), 0, 2**bits - 1)
    return Image(frame, bits, name)
