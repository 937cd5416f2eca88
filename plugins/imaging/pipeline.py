"""One frame through the pipeline: background, hot pixels, detection, both centroids, as a star table."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from .background import Background, estimate_background
from .centroid import Centroids, psf_fit, weighted_centroid
from .detect import Detections, detect
from .gain import GainEstimate, estimate_gain
from .hotpixels import hot_pixel_mask, repair
from .image import Image
from .psf_field import PsfField, fit_psf_field

MIN_SHAPE_STARS = 10  # bright stars needed to fit a frame's PSF shape from them alone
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
    gain: float | str | None = None  # e⁻/ADU; "auto": estimated from the frames' backgrounds (.gain); None: no shot noise
    hot_min_frames: int = 3
    psf_shape: str = "star"  # "star": one circular width fitted per star; "frame": one PSF shape per frame (.psf_field)
    shape_snr_min: float = 20.0  # stars that define the frame's PSF shape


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
    psf_free: Centroids | None = None  # the free-width fit where ``psf`` holds the frame's shape
    psf_field: PsfField | None = None
    gain: GainEstimate | None = None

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
        ``extended`` (free-width PSF fit's width outside 0.5 .. 2 times the frame's PSF shape there, or its
        median: a blend, a galaxy, a satellite trail).
        """
        c, d = self.centroids(method), self.detections
        free = self.psf_free or self.psf
        width = free.width
        if self.psf_field is not None:
            typical = np.sqrt(np.prod(self.psf_field(np.nan_to_num(free.u), np.nan_to_num(free.v)), axis=1))
        else:
            typical = np.median(width[free.ok]) if free.ok.any() else np.nan
        extended = free.ok & ((width < 0.5 * typical) | (width > 2.0 * typical))
        out = np.full(len(self), "", dtype=object)
        for flag, name in ((extended, "extended"), (~c.ok, "centroid_failed"),
                           (d.blended, "blended"), (d.edge, "edge"), (d.single_pixel, "single_pixel")):
            out[flag] = name
        return out

    def usable(self, method: str) -> np.ndarray:
        return self.reasons(method) == ""


def _gain(config: PipelineConfig, images: Sequence[Image], backgrounds: Sequence[Background]
          ) -> tuple[float | None, GainEstimate | None]:
    """The configured gain, or with ``"auto"`` the estimate over ``images`` (their sources masked: pixels 3σ above
    the background and 2 px around them)."""
    if config.gain != "auto":
        return config.gain, None
    import cv2

    masks = []
    for im, bg in zip(images, backgrounds):
        bright = ((im.data - bg.level) > 3 * bg.noise).astype(np.uint8)
        masks.append(cv2.dilate(bright, np.ones((5, 5), np.uint8)).astype(bool) | im.saturated)
    est = estimate_gain([im.data for im in images], masks, config.cell_px)
    return (est.gain if est else None), est


def measure(image: Image, bad: np.ndarray | None = None, config: PipelineConfig = PipelineConfig(),
            background: Background | None = None, gain: GainEstimate | None = None) -> StarTable:
    """Detect and centroid the stars of ``image``; ``bad`` marks known bad (hot) pixels; ``gain`` one estimated
    over several frames (with ``config.gain == "auto"``; otherwise from this frame)."""
    exclude = image.saturated if bad is None else image.saturated | bad
    bg = background or estimate_background(image.data, config.cell_px, exclude=exclude)
    g, gain = (gain.gain, gain) if gain is not None and config.gain == "auto" else _gain(config, [image], [bg])
    data = image.data if bad is None else repair(image.data, bad)
    residual = data - bg.level
    det = detect(residual, bg.noise, config.nsigma, config.smooth_px, config.grow_px,
                 single_pixel_fraction=config.single_pixel_fraction)
    # the background map's noise holds the sky's own shot noise; the star's is added per pixel with the gain
    mom = weighted_centroid(residual, det.labels, bg.noise, g)
    n = len(det)
    start_u = np.where(mom.ok, mom.u, det.peak_u)
    start_v = np.where(mom.ok, mom.v, det.peak_v)
    width0 = np.clip(np.where(np.isfinite(mom.width) & (mom.width > 0.3), mom.width, 0.8), 0.3, 2.0)
    flux0 = np.maximum(mom.flux, det.peak)
    free = psf_fit(residual, bg.noise, start_u, start_v, flux0, width0, config.psf_half_px, exclude, g,
                   widths="elliptical" if config.psf_shape == "frame" else "circular")
    vv, uu = np.nonzero(det.labels)
    ll = det.labels[vv, uu]
    var = np.bincount(ll, bg.noise[vv, uu] ** 2, n + 1)[1:]
    saturated = np.bincount(ll, image.saturated[vv, uu], n + 1)[1:] > 0
    with np.errstate(divide="ignore", invalid="ignore"):
        snr = mom.flux / np.sqrt(var + (0 if g is None else np.maximum(mom.flux, 0) / g))
    fit, psf_field, psf_free = free, None, None
    if config.psf_shape == "frame":
        clean = free.ok & ~saturated & ~det.blended & ~det.edge & ~det.single_pixel
        if np.sum(clean & (snr > config.shape_snr_min)) >= MIN_SHAPE_STARS:
            clean &= snr > config.shape_snr_min  # else (a faint field) all clean stars, weighted by their SNR
        psf_field = fit_psf_field(free.u[clean], free.v[clean], free.width_uv[clean],
                                  free.width_uv[clean] / snr[clean, None], image.shape)
        if psf_field is not None:
            su, sv = np.where(free.ok, free.u, start_u), np.where(free.ok, free.v, start_v)
            shape = np.clip(psf_field(su, sv), 0.25, 3.0 * config.psf_half_px)
            fit = psf_fit(residual, bg.noise, su, sv, np.where(free.ok, free.flux, flux0), shape, config.psf_half_px,
                          exclude, g, widths="fixed")
            psf_free = free
    return StarTable(image.name, image.shape, bg, det, mom, fit, snr, saturated,
                     int(bad.sum()) if bad is not None else 0, psf_free=psf_free, psf_field=psf_field, gain=gain)


def measure_frames(images: Sequence[Image], config: PipelineConfig = PipelineConfig()) -> list[StarTable]:
    """:func:`measure` for frames of one detector, with hot pixels found across them (same pixel, several frames).

    The hot-pixel search needs at least ``config.hot_min_frames`` frames of one shape; with fewer, only the
    per-source single-pixel test applies. With ``config.gain == "auto"`` the gain is estimated over all
    frames of one shape together.
    """
    backgrounds = [estimate_background(im.data, config.cell_px, exclude=im.saturated) for im in images]
    bad = None
    shapes = {im.shape for im in images}
    if len(images) >= config.hot_min_frames and len(shapes) == 1:
        bad = hot_pixel_mask([im.data - bg.level for im, bg in zip(images, backgrounds)],
                             [bg.noise for bg in backgrounds], config.hot_min_frames, config.nsigma)
    gain = _gain(config, images, backgrounds)[1] if images and len(shapes) == 1 else None
    return [measure(im, bad, config, bg, gain) for im, bg in zip(images, backgrounds)]
