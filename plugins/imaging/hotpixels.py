"""Hot pixels: single pixels that are bright in several frames at the same place.

A star moves between frames of different pointings and always covers several pixels; a hot pixel stays
and stands alone. A pixel is flagged when, in at least ``min_frames`` frames, it exceeds ``nsigma`` times
the noise above the background *and* its brightest 8-neighbour holds less than ``isolation`` of its value
(so that a staring sensor's stars, repeated at the same pixel, are not flagged).
"""
from __future__ import annotations

from typing import Sequence

import numpy as np


def single_pixel_spikes(residual: np.ndarray, noise: np.ndarray, nsigma: float = 5.0,
                        isolation: float = 0.5) -> np.ndarray:
    """Pixels above ``nsigma`` · noise whose brightest 8-neighbour is below ``isolation`` of their value."""
    import cv2

    ring = np.ones((3, 3), np.uint8)
    ring[1, 1] = 0
    neighbour_max = cv2.dilate(residual.astype(np.float32), ring, borderType=cv2.BORDER_REPLICATE)
    return (residual > nsigma * noise) & (neighbour_max < isolation * residual)


def hot_pixel_mask(residuals: Sequence[np.ndarray], noises: Sequence[np.ndarray], min_frames: int = 3,
                   nsigma: float = 5.0, isolation: float = 0.5) -> np.ndarray:
    """Boolean mask of hot pixels from background-subtracted frames of one detector (same shape, ADU)."""
    if not residuals:
        raise ValueError("no frames given")
    shape = residuals[0].shape
    count = np.zeros(shape, np.int32)
    for residual, noise in zip(residuals, noises, strict=True):
        if residual.shape != shape:
            raise ValueError(f"frames differ in shape: {residual.shape} vs {shape}")
        count += single_pixel_spikes(residual, noise, nsigma, isolation)
    return count >= min_frames


def repair(data: np.ndarray, bad: np.ndarray) -> np.ndarray:
    """``data`` with the ``bad`` pixels replaced by the median of their 3 × 3 neighbourhood."""
    import cv2

    if not bad.any():
        return data
    med = cv2.medianBlur(data.astype(np.float32), 3).astype(np.float64)
    return np.where(bad, med, data)
