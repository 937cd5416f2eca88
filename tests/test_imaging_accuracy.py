"""Centroid accuracy of both methods on simulated frames like the real ones (PSF σ, background, noise
measured on the real frames), with the pixel-phase bias (S-curve). Bounds come from the measured numbers
(docs/sky.md, table from ``metrostand sky centroid-accuracy`` with 1024² frames) with margins for the
smaller frames here (~900 stars per flux)."""
from __future__ import annotations


import numpy as np
import pytest

from metrostand.plugins.imaging.accuracy import centroid_accuracy, frame_statistics, phase_fit
from metrostand.plugins.imaging.image import read_image
from metrostand.plugins.imaging.pipeline import measure_frames
from shared_data import SKY_FRAMES, needs_sky_frames

FRAMES = SKY_FRAMES


@pytest.fixture(scope="module")
def study():
    stats = frame_statistics(measure_frames([read_image(p) for p in FRAMES[3:]]))
    rows = centroid_accuracy(stats, [200, 1000, 3000], (512, 512), seed=1)
    return stats, {(r.method, r.flux_adu): r for r in rows}


@needs_sky_frames
def test_real_frames_are_undersampled_and_background_limited(study):
    stats, _ = study
    assert 0.5 < stats.psf_sigma_px < 0.7  # FWHM ≈ 1.4 px
    assert 5 < stats.noise_adu < 12 and 80 < stats.background_adu < 300
    assert 100 < stats.flux_quantiles_adu[1] < 400  # the median star is faint: SNR ≈ 5–10


@needs_sky_frames
def test_psf_fit_reaches_the_cramer_rao_bound_without_phase_bias(study):
    _, rows = study
    for flux in (200, 1000, 3000):
        r = rows["psf", flux]
        assert r.detected > 0.9
        assert r.rms_px < 1.2 * r.crlb_px, flux  # measured 1.04–1.10 × CRLB
        assert 0.85 < r.pull_std < 1.15, flux  # reported σ is right
        assert abs(r.phase_amp_px) < 4 * r.phase_amp_sigma_px + 0.002, flux  # measured ≤ 0.0003 px
        assert abs(r.bias_px) < 0.01


@needs_sky_frames
def test_moment_centroid_is_noisier_and_shows_a_small_s_curve(study):
    _, rows = study
    limits = {200: 0.30, 1000: 0.13, 3000: 0.06}  # measured 0.236, 0.104, 0.045 px
    for flux, limit in limits.items():
        r = rows["moment", flux]
        assert r.rms_px < limit, flux
        assert 0.85 < r.pull_std < 1.15, flux
        assert abs(r.phase_amp_px) < 0.03, flux  # measured −0.021 ± 0.004 px at flux 200, below 0.002 above
        assert r.rms_px > 2 * rows["psf", flux].rms_px  # the fit wins by 2.5–8 ×


def test_phase_fit_recovers_a_known_s_curve():
    rng = np.random.default_rng(0)
    frac = rng.uniform(0, 1, 5000)
    err = 0.03 * np.sin(2 * np.pi * frac) + rng.normal(0, 0.01, frac.size)
    amp, sigma, curve = phase_fit(frac, err)
    assert amp == pytest.approx(0.03, abs=4 * sigma) and sigma < 0.001
    assert curve[2] == pytest.approx(0.03 * np.sin(2 * np.pi * 0.25), abs=0.003)
