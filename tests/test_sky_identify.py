"""Sky plugin, identification: the six real frames plate-solved with cedar-solve and matched to Hipparcos."""
from __future__ import annotations

import json
from datetime import datetime
from pathlib import Path

import numpy as np
import pytest

from metrostand.cli import main
from metrostand.plugins.sky.identify import identify_frames, match_sources
from metrostand.plugins.sky.names import parse_frame_name

SKY = Path(__file__).parent / "data" / "sky"
FRAMES = sorted(SKY.glob("*.tiff"))


@pytest.fixture(scope="module")
def solved():
    return identify_frames(FRAMES)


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


def test_bad_frames_are_reported_by_name_and_the_rest_goes_on(tmp_path):
    junk = tmp_path / "junk.tiff"
    junk.write_bytes(b"not an image")
    dark = tmp_path / "dark.npy"
    np.save(dark, np.random.default_rng(0).normal(1600, 120, (768, 1024)).astype(np.uint16))  # no stars
    frames = identify_frames([FRAMES[0], junk, dark, tmp_path / "gone.tiff"])
    assert [f.status for f in frames] == ["ok", "unreadable", "too_few_stars", "unreadable"]
    assert "junk.tiff" in frames[1].message and "gone.tiff" in frames[3].message
    assert frames[0].source.size >= 60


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
