"""Image pipeline (metrostand.plugins.imaging) on synthetic frames with a known truth and on the real sky frames."""
from __future__ import annotations


import numpy as np
import pytest

from metrostand.plugins.imaging.background import estimate_background
from metrostand.plugins.imaging.centroid import crlb_sigma, pixel_integrated_gaussian, psf_fit
from metrostand.plugins.imaging.detect import detect
from metrostand.plugins.imaging.hotpixels import hot_pixel_mask
from metrostand.plugins.imaging.image import ImageReadError, from_array, read_image
from metrostand.plugins.imaging.pipeline import measure, measure_frames
from metrostand.plugins.imaging.simulate import noisy_frame, render_stars
from shared_data import SKY_FRAMES, needs_sky_frames

FRAMES = SKY_FRAMES


# -- reading -------------------------------------------------------------------------------------
@needs_sky_frames
def test_real_frame_is_12_bit_in_16_bit_words():
    im = read_image(FRAMES[1])
    assert im.shape == (768, 1024) and im.bits == 12 and im.saturation == 4095
    assert im.data.max() == 4095 and im.saturated.sum() == 9  # 65535 in the file reads as saturated
    assert np.all(im.data == np.round(im.data))


def test_bit_depths_and_bad_files(tmp_path):
    assert from_array(np.array([[0, 255]], np.uint8)).bits == 8
    ten = from_array((np.arange(1024, dtype=np.uint16) << 6).reshape(32, 32))
    assert ten.bits == 10 and ten.data.max() == 1023
    with pytest.raises(ImageReadError, match="nothere.tiff"):
        read_image(tmp_path / "nothere.tiff")
    junk = tmp_path / "junk.tiff"
    junk.write_bytes(b"not a tiff at all")
    with pytest.raises(ImageReadError, match="junk.tiff"):
        read_image(junk)
    rgb = tmp_path / "rgb.npy"
    np.save(rgb, np.zeros((4, 4, 3), np.uint16))
    with pytest.raises(ImageReadError, match="rgb.npy.*2-D"):
        read_image(rgb)


# -- background, PSF model -----------------------------------------------------------------------
def test_background_follows_a_gradient_under_stars():
    rng = np.random.default_rng(1)
    h, w = 256, 320
    vv, uu = np.mgrid[:h, :w]
    level = 100 + 0.2 * uu + 0.1 * vv
    stars = render_stars((h, w), rng.uniform(5, w - 5, 60), rng.uniform(5, h - 5, 60), rng.uniform(500, 5000, 60), 0.6)
    im = noisy_frame(stars + level, 0.0, 6.0, None, rng)
    bg = estimate_background(im.data)
    assert np.median(np.abs(bg.level - level)[16:-16, 16:-16]) < 0.5  # ADU; the noise is 6 ADU
    assert bg.noise_rms == pytest.approx(6.0, rel=0.08)  # 12-bit rounding adds 1/12 ADU²


def test_pixel_integrated_gaussian_and_its_derivatives():
    grid = np.arange(-8, 9, dtype=float)[None, :]
    c, s = np.array([0.3]), np.array([0.7])
    e, de_dc, de_ds = pixel_integrated_gaussian(c, s, grid)
    assert e.sum() == pytest.approx(1.0, abs=1e-9)
    h = 1e-6
    num_c = (pixel_integrated_gaussian(c + h, s, grid)[0] - pixel_integrated_gaussian(c - h, s, grid)[0]) / (2 * h)
    num_s = (pixel_integrated_gaussian(c, s + h, grid)[0] - pixel_integrated_gaussian(c, s - h, grid)[0]) / (2 * h)
    np.testing.assert_allclose(de_dc, num_c, atol=1e-8)
    np.testing.assert_allclose(de_ds, num_s, atol=1e-8)


# -- detection, hot pixels, centroids -------------------------------------------------------------
def _field(rng, n=40, flux=(400, 4000), sigma=0.6, noise=7.0, shape=(200, 260)):
    u = rng.uniform(8, shape[1] - 8, n)
    v = rng.uniform(8, shape[0] - 8, n)
    f = rng.uniform(*flux, n)
    keep = np.ones(n, bool)
    for i in range(n):  # keep stars apart so that each is one source
        keep[i] = np.all(np.hypot(u[:i][keep[:i]] - u[i], v[:i][keep[:i]] - v[i]) > 10)
    return u[keep], v[keep], f[keep], noise, sigma, shape


def test_detection_and_both_centroids_recover_the_truth():
    rng = np.random.default_rng(2)
    u, v, f, noise, sigma, shape = _field(rng)
    im = noisy_frame(render_stars(shape, u, v, f, sigma), 150.0, noise, None, rng)
    hot = (37, 101)
    im.data[hot] = 2000  # a hot pixel
    table = measure(im)
    d = table.detections
    assert d.single_pixel.sum() == 1 and (d.peak_v[d.single_pixel][0], d.peak_u[d.single_pixel][0]) == hot
    for method in ("moment", "psf"):
        c = table.centroids(method)
        ok = table.usable(method)
        dist = np.hypot(c.u[ok][:, None] - u, c.v[ok][:, None] - v)
        nearest = dist.argmin(axis=1)
        assert ok.sum() == u.size and np.unique(nearest).size == u.size
        du = c.u[ok] - u[nearest]
        pull = du / c.sigma_u[ok]
        assert np.sqrt(np.mean(du**2)) < (0.15 if method == "moment" else 0.04), method
        assert 0.5 < np.std(pull) < 2.0, method  # uncertainties of the right size
    assert np.median(table.psf.width[table.usable("psf")]) == pytest.approx(sigma, abs=0.05)


def test_psf_fit_ignores_saturated_pixels_and_reaches_the_bound():
    rng = np.random.default_rng(3)
    n = 400
    u = 20 + rng.uniform(-0.5, 0.5, n) + 30 * np.arange(n) % 600
    v = np.full(n, 12.0) + rng.uniform(-0.5, 0.5, n) + 25 * (30 * np.arange(n) // 600)
    shape = (int(v.max()) + 13, 620)
    sig = render_stars(shape, u, v, np.full(n, 1500.0), 0.6)
    im = noisy_frame(sig, 100.0, 7.0, None, rng)
    res = im.data - 100.0
    noise = np.full(shape, 7.0)
    fit = psf_fit(res, noise, np.round(u), np.round(v), np.full(n, 1000.0), 0.8)
    err = fit.u - u
    bound = crlb_sigma(1500.0, 0.6, 7.0)
    assert fit.ok.all() and np.std(err) < 1.3 * bound
    # clip the cores: the fit on the wings stays unbiased
    clipped = np.minimum(res, 300.0)
    fit_c = psf_fit(clipped, noise, np.round(u), np.round(v), np.full(n, 1000.0), 0.8, bad=clipped >= 300.0)
    assert fit_c.ok.mean() > 0.95 and abs(np.mean(fit_c.u[fit_c.ok] - u[fit_c.ok])) < 0.02


def test_a_frame_without_stars_gives_an_empty_table():
    im = noisy_frame(np.zeros((64, 64)), 100.0, 5.0, None, np.random.default_rng(6))
    table = measure(im)
    assert len(table) == 0 and table.usable("psf").size == 0 and table.moment.u.size == 0


def test_hot_pixels_repeat_across_frames_stars_do_not():
    rng = np.random.default_rng(4)
    shape = (120, 160)
    frames, noises = [], []
    for _ in range(4):
        u, v, f, noise, sigma, _ = _field(rng, n=15, shape=shape)
        im = noisy_frame(render_stars(shape, u, v, f, sigma), 0.0, noise, None, rng)
        im.data[50, 60] = 300.0
        frames.append(im.data)
        noises.append(np.full(shape, noise))
    mask = hot_pixel_mask(frames, noises, min_frames=3)
    assert mask.sum() == 1 and mask[50, 60]


def test_close_pairs_are_flagged_as_blended():
    shape = (60, 100)
    u, v = [20.0, 25.0, 50.0, 56.0, 85.0], [30.0, 30.0, 30.0, 30.0, 30.0]
    sig = render_stars(shape, u, v, [3000.0, 3000.0, 200.0, 200.0, 3000.0], 0.6)
    d = detect(sig, np.full(shape, 5.0), grow_px=2)
    # a merged pair (two maxima, one component), a pair whose grown footprints touch, a lone star
    assert dict(zip(d.peak_u.tolist(), d.blended.tolist())) == {25: True, 50: True, 56: True, 85: False}


# -- the real frames -------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def real_tables():
    return measure_frames([read_image(p) for p in FRAMES])


@needs_sky_frames
def test_real_frames_give_sharp_stars_and_hot_pixels(real_tables):
    for t in real_tables:
        ok = t.usable("psf")
        assert ok.sum() >= 60, t.name  # the sparsest frame holds ~80 sources above 5σ
        assert 0.5 < np.median(t.psf.width[ok]) < 0.7, t.name  # PSF σ ≈ 0.58 px: undersampled
        assert t.hot_pixels >= 30, t.name  # the same detector's hot pixels, found across frames
        assert np.all(t.psf.sigma_u[ok] > 0) and np.all(np.isfinite(t.moment.sigma_u[ok]))
