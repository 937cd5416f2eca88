"""One frame through the pipeline: background, hot pixels, detection, both centroids, as a star table."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from .background import Background, estimate_background
from .centroid import Centroids, psf_fit, weighted_centroid
from .detect import Detections, detect
from .hotpixels import hot_pixel_mask, repair
from .image import Image

METHODS = ("moment", "psf")  # intensity-weighted centroid on the grown component; pixel-integrated Gaussian fit


@dataclass(frozen=True)
class PipelineConfig:
    """Settings of the image pipeline (pixels, ADU, e⁻/ADU). See the modules for their meaning."""

    cell_px: int = 32
    nsigma: float = 5.0
    smooth_px: float = 1.0
    grow_px: int = 1
    single_pixel_fraction: float = 0.7
    psf_half_px: int = 4
    gain: float | None = None
    hot_min_frames: int = 3


@dataclass(frozen=True)
class StarTable:
    """The sources of one frame: detections, both centroids, signal-to-noise and flags (indexed alike)."""

    name: str
    shape: tuple[int, int]
    background: Background
    detections: Detections
    moment: Centroids
    psf: Centroids
    snr: np.ndarray
    saturated: np.ndarray
    hot_pixels: int = 0
    meta: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.detections)

    def centroids(self, method: str) -> Centroids:
        if method not in METHODS:
            raise ValueError(f"unknown centroid method {method!r} (known: {', '.join(METHODS)})")
        return self.moment if method == "moment" else self.psf

    def reasons(self, method: str) -> np.ndarray:
        """Why each source is unfit for astrometry with ``method`` (``""`` where it is fit).

        ``single_pixel`` (hot pixel, cosmic ray), ``edge`` (footprint on the border), ``blended``
        (unresolved or touching neighbours), ``centroid_failed``,
        ``extended`` (fitted PSF width outside 0.5 .. 2 times the frame's median: a blend, a galaxy, a
        satellite trail).
        """
        c, d = self.centroids(method), self.detections
        width = self.psf.width
        typical = np.median(width[self.psf.ok]) if self.psf.ok.any() else np.nan
        extended = self.psf.ok & ((width < 0.5 * typical) | (width > 2.0 * typical))
        out = np.full(len(self), "", dtype=object)
        for flag, name in ((extended, "extended"), (~c.ok, "centroid_failed"),
                           (d.blended, "blended"), (d.edge, "edge"), (d.single_pixel, "single_pixel")):
            out[flag] = name
        return out

    def usable(self, method: str) -> np.ndarray:
        return self.reasons(method) == ""


def measure(image: Image, bad: np.ndarray | None = None, config: PipelineConfig = PipelineConfig(),
            background: Background | None = None) -> StarTable:
    """Detect and centroid the stars of ``image``; ``bad`` marks known bad (hot) pixels."""
    exclude = image.saturated if bad is None else image.saturated | bad
    bg = background or estimate_background(image.data, config.cell_px, exclude=exclude)
    data = image.data if bad is None else repair(image.data, bad)
    residual = data - bg.level
    det = detect(residual, bg.noise, config.nsigma, config.smooth_px, config.grow_px,
                 single_pixel_fraction=config.single_pixel_fraction)
    mom = weighted_centroid(residual, det.labels, bg.noise, config.gain)
    n = len(det)
    start_u = np.where(mom.ok, mom.u, det.peak_u)
    start_v = np.where(mom.ok, mom.v, det.peak_v)
    width0 = np.clip(np.where(np.isfinite(mom.width) & (mom.width > 0.3), mom.width, 0.8), 0.3, 2.0)
    fit = psf_fit(residual, bg.noise, start_u, start_v, np.maximum(mom.flux, det.peak), width0,
                  config.psf_half_px, exclude, config.gain)
    vv, uu = np.nonzero(det.labels)
    ll = det.labels[vv, uu]
    var = np.bincount(ll, bg.noise[vv, uu] ** 2, n + 1)[1:]
    saturated = np.bincount(ll, image.saturated[vv, uu], n + 1)[1:] > 0
    with np.errstate(divide="ignore", invalid="ignore"):
        snr = mom.flux / np.sqrt(var + (0 if config.gain is None else np.maximum(mom.flux, 0) / config.gain))
    return StarTable(image.name, image.shape, bg, det, mom, fit, snr, saturated,
                     int(bad.sum()) if bad is not None else 0)


def measure_frames(images: Sequence[Image], config: PipelineConfig = PipelineConfig()) -> list[StarTable]:
    """:func:`measure` for frames of one detector, with hot pixels found across them (same pixel, several frames).

    The hot-pixel search needs at least ``config.hot_min_frames`` frames of one shape; with fewer, only the
    per-source single-pixel test applies.
    """
    backgrounds = [estimate_background(im.data, config.cell_px, exclude=im.saturated) for im in images]
    bad = None
    shapes = {im.shape for im in images}
    if len(images) >= config.hot_min_frames and len(shapes) == 1:
        bad = hot_pixel_mask([im.data - bg.level for im, bg in zip(images, backgrounds)],
                             [bg.noise for bg in backgrounds], config.hot_min_frames, config.nsigma)
    return [measure(im, bad, config, bg) for im, bg in zip(images, backgrounds)]
