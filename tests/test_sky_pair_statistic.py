"""The held-out pair statistic against its noise floor on simulated frames with a known truth (issue 15).

Stars spread over an 11° field, the camera of the real frames with a pixel-phase S-curve, centroids with
the stated σ of faint and bright stars; the camera is fitted on four frames, the fifth evaluated with it
fixed. A right model must leave the noise floor, whatever the S-curve does to the measured positions.
"""
from __future__ import annotations

import numpy as np
import pytest

from metrostand.plugins.sky.calibrate import ARCSEC, SkyCamera, fit_sky, initial_camera, weighted_rms
from metrostand.plugins.sky.identify import FrameMatches
from sky_sim import TRUE
from sky_sim import camera as _camera
from sky_sim import frames as _frames

def _inverted_pair_errors(ev, camera: SkyCamera, held: FrameMatches) -> np.ndarray:
    """What the pair statistic did before issue 15: each measured centroid back-projected through the whole
    camera, the S-curve inverted at the noisy measured position."""
    w = camera.backproject(ev.values, np.column_stack([held.u, held.v])[ev.kept[0]])
    s = held.s[ev.kept[0]]
    i, j = np.triu_indices(len(w), 1)
    return (np.arccos(np.clip(np.sum(w[i] * w[j], 1), -1, 1)) - np.arccos(np.clip(np.sum(s[i] * s[j], 1), -1, 1))) / ARCSEC


def _held_out_ratio(frames: list[FrameMatches], with_phase: bool, inverted: bool = False) -> float:
    """Leave one frame out: pooled held-out pair RMS over the pooled noise floor."""
    camera = _camera(with_phase)
    errors, noise = [], []
    for k, held in enumerate(frames):
        train = fit_sky([f for j, f in enumerate(frames) if j != k], camera, initial_camera(camera, 35.0))
        ev = fit_sky([held], camera, train.values, free=[], sigma0=train.sigma0_px)
        errors.append(_inverted_pair_errors(ev, camera, held) if inverted else ev.pair_errors_arcsec[0])
        noise.append(ev.pair_noise_var_arcsec2[0])
    ones = [np.ones(e.size) for e in errors]
    return weighted_rms(errors, ones) / weighted_rms(noise, ones, squared=True)


@pytest.mark.parametrize("seed", [0, 1])
def test_pixel_phase_model_leaves_the_noise_floor_on_held_out_pairs(seed):
    frames = _frames(np.random.default_rng(seed))
    right, base = _held_out_ratio(frames, True), _held_out_ratio(frames, False)
    assert right == pytest.approx(1.0, abs=0.04)  # the S-curve evaluated at the predicted centroid: 0.98–1.01
    assert base > right + 0.04  # without it the S-curve (0.045 px RMS per coordinate) stays in the pairs: 1.06–1.08
    # the statistic before issue 15 inverted the S-curve at the noisy measured centroid: the right model then
    # looked worse than none (1.07–1.10), which is how the pixel phase lost its held-out gain on faint stars
    assert _held_out_ratio(frames, True, inverted=True) > base


def test_outliers_are_clipped_at_the_tail_of_a_one_dimensional_5_sigma():
    """A star 5.6 σ off (2-D tail 1.5e-7) is dropped, one 5.1 σ off (tail 2.3e-6) kept: the clip radius has the
    tail of a one-dimensional 5 σ (5.7e-7); ``clip · √2`` (7.07 σ, before issue 15) kept both."""
    from dataclasses import replace

    from metrostand.plugins.sky.calibrate import clip_radius

    assert clip_radius(5.0) == pytest.approx(5.361, abs=1e-3)
    rng = np.random.default_rng(3)
    frames = _frames(rng, n_frames=1, stars=300)
    camera = _camera(True)
    truth = np.array([TRUE[n] for n in camera.names])
    f = frames[0]
    clean = fit_sky(frames, camera, truth, sigma0=0.0)  # noise as stated: nothing beyond the radius
    assert clean.kept[0].all()
    pred = np.column_stack([f.u, f.v]) - clean.residuals[0]
    u, v = f.u.copy(), f.v.copy()
    for k, n_sigma in ((0, 5.6), (1, 5.1)):  # two stars moved n σ (their own, σ0 = 0) off along u
        u[k], v[k] = pred[k, 0] + n_sigma * f.sigma[k], pred[k, 1]
    fit = fit_sky([replace(f, u=u, v=v)], camera, truth, sigma0=0.0)
    assert not fit.kept[0][0] and fit.kept[0][1] and fit.kept[0][2:].all()
