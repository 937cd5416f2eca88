"""Star detection: matched filter, threshold, OpenCV connected components, grown footprints.

The background-subtracted frame is smoothed with a Gaussian of about the PSF's width (the matched filter
of a faint point source), thresholded at ``nsigma`` times the smoothed noise and cut into 8-connected
components. Each component's footprint is then grown by ``grow_px`` pixels so that the centroid sees the
PSF's wings. Components whose flux sits in a single pixel (hot pixels, cosmic rays) are flagged.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Detections:
    """Detected sources of one frame; per-source arrays are indexed by label - 1.

    ``labels``: grown footprints (0 = background, int32, shape of the frame); ``peak_u``/``peak_v``: the
    brightest pixel (column, row); ``peak``: its value above the background (ADU); ``area``: pixels above
    the threshold; ``single_pixel``: flux concentrated in one pixel; ``blended``: the component holds
    several significant maxima or its grown footprint touches another source's; ``edge``: the footprint
    touches the frame's border.
    """

    labels: np.ndarray
    peak_u: np.ndarray
    peak_v: np.ndarray
    peak: np.ndarray
    area: np.ndarray
    single_pixel: np.ndarray
    blended: np.ndarray
    edge: np.ndarray

    def __len__(self) -> int:
        return int(self.peak.size)


def _smoothing_noise_factor(sigma_px: float) -> tuple[np.ndarray, float]:
    """Separable Gaussian kernel and the factor by which it scales white noise's σ."""
    import cv2

    k = cv2.getGaussianKernel(2 * int(np.ceil(3 * sigma_px)) + 1, sigma_px).ravel()
    return k, float(np.sum(k**2))  # 2-D factor: sqrt(sum(k²)²) = sum(k²)


def detect(residual: np.ndarray, noise: np.ndarray, nsigma: float = 5.0, smooth_px: float = 1.0,
           grow_px: int = 1, min_area: int = 1, single_pixel_fraction: float = 0.7) -> Detections:
    """Detect sources in a background-subtracted frame ``residual`` with per-pixel ``noise`` (both ADU).

    ``single_pixel_fraction``: a source whose peak pixel holds more than this fraction of the flux in the
    3 × 3 pixels around it is flagged ``single_pixel`` (a Gaussian PSF of σ ≥ 0.5 px puts at most 0.47
    of that flux in its central pixel).
    """
    import cv2

    h, w = residual.shape
    res32 = residual.astype(np.float32)
    k, factor = _smoothing_noise_factor(smooth_px)
    smooth = cv2.sepFilter2D(res32, -1, k, k, borderType=cv2.BORDER_REFLECT)
    mask = (smooth > nsigma * factor * noise).astype(np.uint8)
    n, lab, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8, ltype=cv2.CV_32S)
    area = stats[1:, cv2.CC_STAT_AREA]
    keep = np.flatnonzero(area >= min_area) + 1
    remap = np.zeros(n, np.int32)
    remap[keep] = np.arange(1, keep.size + 1)
    lab = remap[lab]
    area = area[keep - 1]
    m = keep.size

    # brightest pixel of each component (in the unsmoothed frame)
    vv, uu = np.nonzero(lab)
    ll = lab[vv, uu]
    order = np.lexsort((residual[vv, uu], ll))
    last = np.r_[np.flatnonzero(np.diff(ll[order])), ll.size - 1] if ll.size else np.zeros(0, int)
    peak_v, peak_u = vv[order][last], uu[order][last]
    peak = residual[peak_v, peak_u]

    box9 = cv2.boxFilter(res32, -1, (3, 3), normalize=False, borderType=cv2.BORDER_REFLECT)
    with np.errstate(divide="ignore", invalid="ignore"):
        single = peak / box9[peak_v, peak_u] > single_pixel_fraction

    # several significant maxima of the matched-filtered frame in one component: unresolved neighbours
    maxima = (smooth >= cv2.dilate(smooth, np.ones((3, 3), np.uint8))) & (smooth > 2 * nsigma * factor * noise)
    multi = np.bincount(lab[maxima & (lab > 0)], minlength=m + 1) > 1

    kernel = np.ones((2 * grow_px + 1, 2 * grow_px + 1), np.uint8)
    labf = lab.astype(np.float32)
    grown_max = cv2.dilate(labf, kernel, borderType=cv2.BORDER_CONSTANT, borderValue=0)
    other = np.where(lab > 0, labf, np.float32(np.inf))
    grown_min = cv2.erode(other, kernel, borderType=cv2.BORDER_CONSTANT, borderValue=float(np.inf))
    grown = grown_max.astype(np.int32)
    conflict = (grown > 0) & (grown_min < grown_max)
    blended = multi.copy()
    blended[grown[conflict]] = True
    blended[np.minimum(grown_min[conflict], m).astype(np.int32)] = True
    border = np.unique(np.r_[grown[0], grown[-1], grown[:, 0], grown[:, -1]])
    edge = np.zeros(m + 1, bool)
    edge[border] = True
    return Detections(grown, peak_u, peak_v, peak, area, single, blended[1:], edge[1:])
