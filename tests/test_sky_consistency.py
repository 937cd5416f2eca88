"""The sky diagnosis tests its extended model like the base one (issue 15), on simulated frames with a known
truth (:mod:`sky_sim`): consistent when the catalogue explains everything, and "unexplained", with the
residual variable and the size of the structure, when something outside the catalogue is left."""
from __future__ import annotations

import numpy as np
import pytest

from metrostand.plugins.sky.calibrate import SkyCamera, fit_sky, initial_camera
from metrostand.plugins.sky.diagnosis import diagnose_sky
from metrostand.plugins.sky.report import consistency_line
from sky_sim import frames

PLATE = (3e-4, -3e-4, 2e-4, -2e-4, 0.0)  # per frame: f changed in that frame only (thermal focus between exposures)


def _diagnose(frames_) -> dict:
    camera = SkyCamera(0.0069, (1024, 768))
    base = fit_sky(frames_, camera, initial_camera(camera, 35.0))
    return diagnose_sky(frames_, 0.0069, (1024, 768), base, [], alpha=0.01).result


@pytest.mark.parametrize("seed", [0, 1])
def test_clean_frames_leave_a_consistent_extended_model(seed):
    res = _diagnose(frames(np.random.default_rng(seed)))
    assert [c["effect"] for c in res["causes"]] == ["centroid_pixel_phase"]
    ext = res["extended"]
    lo, hi = ext["centroid_chi2"]["chi2_dof_band"]
    assert lo <= ext["centroid_chi2"]["chi2_dof"] <= hi
    assert ext["consistent"] and not ext["failing_tests"] and res["unexplained"] is None
    assert {t["variable"] for t in ext["residual_tests"]} >= {"image_position", "radius", "subpixel_phase", "frame_plate_scale"}
    assert consistency_line(res).startswith("extended model consistent with the centroid noise")


@pytest.mark.parametrize("seed", [0, 1])
def test_a_plate_scale_of_its_own_in_each_frame_is_unexplained_not_forced_into_the_catalogue(seed):
    res = _diagnose(frames(np.random.default_rng(seed), focal_change=PLATE))
    assert [c["effect"] for c in res["causes"]] == ["centroid_pixel_phase"]  # no lens effect takes it
    ext, u = res["extended"], res["unexplained"]
    assert not ext["consistent"]
    assert ext["variable"] == u["variable"] == "frame_plate_scale"
    # 2e-4–3e-4 of 500 px: 0.1–0.15 px at 500 px from the centre, ~0.06 px RMS over a frame's stars
    assert 0.02 < u["structure_px"] < 0.1
    assert u["sigma0_px"] > 0 and u["hidden_bias"]["pair_rms_arcsec"] > 0
    line = consistency_line(res)
    assert line.startswith("extended model NOT consistent") and "frame_plate_scale" in line
