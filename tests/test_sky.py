"""Sky plugin on the six real frames: plate solving (cedar-solve), catalogue matching, joint camera + attitude fit."""
from __future__ import annotations

import json
from datetime import datetime

import numpy as np
import pytest

from metrostand.cli import main
from metrostand.plugins.sky.identify import identify_frames, match_sources
from metrostand.plugins.sky.names import parse_frame_name
from shared_data import SKY_FRAMES, needs_sky_frames

FRAMES = SKY_FRAMES


@pytest.fixture(scope="module")
def solved():
    return identify_frames(FRAMES)


@needs_sky_frames
def test_every_real_frame_solves_and_matches_many_stars(solved):
    assert [f.status for f in solved] == ["ok"] * 6
    for f in solved:
        assert f.source.size >= 60, f.name  # 64 .. 154 matched stars per frame
        assert 11.3 < f.solution["FOV"] < 11.5, f.name  # 35 mm lens, 1024 px of 6.9 µm: 11.4°
        assert f.plate_rms_px < 0.25, f.name  # 0.13 .. 0.19 px with the PSF fit
        assert f.expected_false_matches < 0.5, f.name
        assert np.unique(f.star).size == f.star.size and np.unique(f.source).size == f.source.size
        np.testing.assert_allclose(np.linalg.norm(f.s, axis=1), 1.0, atol=1e-12)
        assert set(f.rejected).isdisjoint(f.source.tolist())
        assert f.source.size + len(f.rejected) == len(f.table)  # every detection is matched or has a reason
        assert {s["radius_px"] for s in f.schedule} == {10.0, 5.0, 3.0, 1.0}  # wide first, then shrink


@needs_sky_frames
def test_pixel_distances_follow_catalogue_angles(solved):
    """Star pairs: image distance / angle is the plate scale, the same in every frame (35 mm, 6.9 µm)."""
    scales = []
    for f in solved:
        i, j = np.triu_indices(f.source.size, 1)
        ang = np.arccos(np.clip(np.sum(f.s[i] * f.s[j], axis=1), -1, 1))
        pix = np.hypot(f.u[i] - f.u[j], f.v[i] - f.v[j])
        near = ang < np.radians(3)  # close to linear over small separations
        scales.append(np.median(pix[near] / ang[near]))
    focal_mm = np.array(scales) * 0.0069
    assert np.ptp(focal_mm) < 0.05 and 34.5 < focal_mm.mean() < 35.5


@needs_sky_frames
def test_names_give_time_and_nominal_pointing():
    n = parse_frame_name(FRAMES[0])
    assert n.time == datetime(2019, 7, 29, 20, 47, 26) and n.alt_deg == 40 and n.az_deg == -135
    assert parse_frame_name("frame.tiff").time is None


def test_matching_safeguards():
    pred = np.array([[10.0, 10.0], [12.0, 10.0], [50.0, 50.0], [80.0, 80.0]])
    uv = np.array([[11.0, 10.0], [50.2, 50.0], [50.9, 50.0], [30.0, 30.0]])
    src, star, why = match_sources(pred, uv, radius=3.0, ratio=3.0)
    assert src.tolist() == [1] and star.tolist() == [2]
    assert why == {0: "ambiguous", 2: "not_mutual", 3: "no_catalogue_star"}


@needs_sky_frames
def test_bad_frames_are_reported_by_name_and_the_rest_goes_on(tmp_path):
    junk = tmp_path / "junk.tiff"
    junk.write_bytes(b"not an image")
    dark = tmp_path / "dark.npy"
    np.save(dark, np.random.default_rng(0).normal(1600, 120, (768, 1024)).astype(np.uint16))  # no stars
    frames = identify_frames([FRAMES[0], junk, dark, tmp_path / "gone.tiff"])
    assert [f.status for f in frames] == ["ok", "unreadable", "too_few_stars", "unreadable"]
    assert "junk.tiff" in frames[1].message and "gone.tiff" in frames[3].message
    assert frames[0].source.size >= 60


@needs_sky_frames
def test_sky_solve_command(tmp_path, capsys):
    out = tmp_path / "id.json"
    junk = tmp_path / "junk.png"
    junk.write_bytes(b"\x89PNG broken")
    assert main(["sky", "solve", str(FRAMES[2]), str(junk), "--fov-deg", "11.4", "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc["format"] == "sky-identification/1"
    ok, bad = doc["frames"]
    assert ok["status"] == "ok" and ok["matched"] == len(ok["stars"]) >= 100
    assert bad["status"] == "unreadable" and "junk.png" in bad["message"]
    assert "unreadable" in capsys.readouterr().out


# -- calibration -------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def calibrated(solved):
    from metrostand.plugins.sky.calibrate import SkyCamera, fit_sky, initial_camera

    camera = SkyCamera(0.0069, (1024, 768))
    return camera, fit_sky(solved, camera, initial_camera(camera, 35.0))


@needs_sky_frames
def test_joint_fit_of_camera_and_attitudes_on_the_real_frames(solved, calibrated):
    from metrostand.plugins.sky.calibrate import attitude_angles

    camera, fit = calibrated
    cam = dict(zip(fit.names, zip(fit.values, fit.sigma)))
    assert 35.2 < cam["f"][0] < 35.4 and cam["f"][1] < 0.01  # 35.289 ± 0.0017 mm
    assert abs(cam["q1"][0]) > 4 * cam["q1"][1]  # radial distortion seen at 8σ
    assert cam["x0"][1] > 1.0  # principal point weakly determined on the sky (trades with attitude, p1/p2)
    assert fit.residual_rms_px() < 0.15 and fit.pair_rms_arcsec() < 8.0  # 0.108 px, 6.1 arcsec
    assert fit.chi2_dof == pytest.approx(1.0, abs=0.02) and 0 < fit.sigma0_px < 0.1
    assert len(fit.frames) == 6 and sum(int(k.sum()) for k in fit.kept) >= 600
    for f, a in zip(solved, fit.attitudes):
        ra, dec, _ = attitude_angles(a)
        assert abs(dec - f.solution["Dec"]) < 0.1 and abs((ra - f.solution["RA"] + 180) % 360 - 180) * np.cos(np.radians(dec)) < 0.1


@needs_sky_frames
def test_fit_recovers_a_known_camera_within_its_sigma(solved, calibrated):
    """Synthetic centroids from the fitted camera and attitudes, noise as stated: the refit lands within 4σ."""
    from dataclasses import replace

    from metrostand.plugins.sky.calibrate import fit_sky, initial_camera

    camera, fit = calibrated
    rng = np.random.default_rng(0)
    fake = []
    for f, a in zip(solved, fit.attitudes):
        uv = camera.project(fit.values, f.s @ a.T)[0]
        sigma = np.full(f.u.size, 0.1)
        uv = uv + rng.normal(0, 0.1, uv.shape)
        fake.append(replace(f, u=uv[:, 0], v=uv[:, 1], sigma=sigma))
    refit = fit_sky(fake, camera, initial_camera(camera, 35.0))
    assert refit.sigma0_px < 0.02
    pull = (refit.values - fit.values) / refit.sigma
    assert np.all(np.abs(pull) < 4), dict(zip(refit.names, pull.round(2)))


@needs_sky_frames
def test_sky_calibrate_command(tmp_path, capsys):
    out = tmp_path / "cal.json"
    junk = tmp_path / "junk.tiff"
    junk.write_bytes(b"nope")
    args = ["sky", "calibrate", *map(str, FRAMES[2:5]), str(junk), "--fov-deg", "11.4", "--json", str(out),
            "--report", str(tmp_path / "rep")]
    assert main(args) == 0
    doc = json.loads(out.read_text())
    assert doc["format"] == "sky-calibration/1" and len(doc["frames"]) == 3
    assert doc["excluded"] == [{"name": "junk.tiff", "status": "unreadable", "message": doc["excluded"][0]["message"]}]
    assert "junk.tiff" in doc["excluded"][0]["message"]
    assert 35.2 < doc["camera"]["parameters"]["f"]["value"] < 35.4
    printed = capsys.readouterr().out  # a dimensionless parameter without the unit "1" (QA finding 13)
    plain = [(k, v) for c in doc["causes"] for k, v in c["parameters"].items() if v["unit"] == "1"]
    assert plain and all(f"{k} = {v['value']:.4g} ± {v['sigma']:.2g})" in printed for k, v in plain)
    assert {"residuals.png", "pair_errors.png", "residuals_before_after.png", "summary.md"} <= {p.name for p in (tmp_path / "rep").iterdir()}
    assert {"baseline", "extended", "causes", "candidates", "unobservable"} <= set(doc) and doc["site"]["frames"] == 3
    # sky evaluate: a frame with the calibrated models held fixed
    ev = tmp_path / "eval.json"
    assert main(["sky", "evaluate", str(FRAMES[0]), "--fov-deg", "11.4", "--model", str(out), "--json", str(ev)]) == 0
    e = json.loads(ev.read_text())
    assert e["format"] == "sky-evaluation/1" and e["baseline"]["pairs"] > 1000
    assert set(e["baseline"]["per_frame"]) == set(e["extended"]["per_frame"]) == {FRAMES[0].name}
    # the noise floor of the evaluated stars (their centroid σ alone) and the ratio of the extended model to it
    assert 0 < e["noise_floor_pair_rms_arcsec"] < e["extended"]["pair_rms_arcsec"]
    assert e["extended_to_noise_floor"] == pytest.approx(e["extended"]["pair_rms_arcsec"] / e["noise_floor_pair_rms_arcsec"])
    assert main(["sky", "evaluate", str(FRAMES[0]), "--model", str(junk), "--json", str(ev)]) == 2
