"""Sky diagnosis on the six real frames: base model rejected, effects named with significance and parameters,
confirmed on held-out frames (leave one frame out), effects the data cannot see listed; the sky extensions'
definitions (ephemeris against ERFA, refraction, aberration, proper motion); ``sky evaluate``."""
from __future__ import annotations

import json
from datetime import datetime
from pathlib import Path

import numpy as np
import pytest

from metrostand.plugins.sky.calibrate import ARCSEC
from metrostand.plugins.sky.effects import apparent, hip2_directions
from metrostand.plugins.sky.ephemeris import earth_barycentric_velocity
from shared_data import SKY_FRAMES, needs_sky_frames

FRAMES = SKY_FRAMES
SCHEMA = Path(__file__).parents[1] / "schemas" / "multifov-diagnosis-1.schema.json"


@pytest.fixture(scope="module")
def run():
    from metrostand.plugins.sky.identify import identify_frames
    from metrostand.plugins.sky.workflow import calibrate_and_diagnose, output_document

    frames = identify_frames(FRAMES)
    base, camera, site, diag = calibrate_and_diagnose(frames, 0.0069, (1024, 768), 35.0)
    return frames, diag, output_document(frames, base, camera, site, diag)


@needs_sky_frames
def test_base_model_fails_chi2_and_its_residuals_follow_subpixel_phase(run):
    _, _, doc = run
    assert [f["matched"] for f in doc["frames"]] == [67, 69, 155, 64, 151, 119]  # noise map from pixel differences (issue 15)
    assert 0.09 < doc["baseline"]["residual_rms_px"] < 0.13  # 0.108 px
    chi2 = doc["chi2_test"]
    assert not chi2["consistent"] and chi2["chi2_dof"] > 3  # 5.1 against the centroid σ alone
    tests = {t["variable"]: t for t in doc["residual_tests"]}
    assert tests["subpixel_phase"]["p_value"] < 1e-20 and tests["atmospheric_refraction"]["p_value"] < 1e-8
    assert tests["magnitude"]["p_value"] > 0.01 and tests["radius"]["p_value"] > 0.01


@needs_sky_frames
def test_the_extended_model_is_tested_like_the_base_and_what_is_left_is_unexplained(run, tmp_path):
    """Issue 15 item 1 on real frames: the four named effects leave structure no catalogue effect takes."""
    from metrostand.plugins.sky.report import consistency_line, write_report

    frames, diag, doc = run
    ext, u = doc["extended"], doc["unexplained"]
    c2 = ext["centroid_chi2"]
    assert not ext["consistent"] and c2["chi2_dof"] > c2["chi2_dof_band"][1]  # 2.4 against the centroid σ alone
    n = len(ext["residual_tests"])
    failing = {t["variable"] for t in ext["failing_tests"]}
    assert failing == {t["variable"] for t in ext["residual_tests"] if t["p_value"] < 0.01 / n}
    assert "magnitude" not in failing and "image_position" in failing  # a field pattern of 0.025 px
    assert u["variable"] == ext["variable"] == ext["failing_tests"][0]["variable"] and u["structure_px"] > 0.01
    assert u["hidden_bias"]["pair_rms_arcsec"] > 0 and u["sigma0_px"] > 0.02
    assert all(b["survives"] for b in doc["backward_elimination"]) and not any(c["provisional"] for c in doc["causes"])
    assert consistency_line(doc).startswith("extended model NOT consistent with the centroid noise")
    files = write_report(doc, diag.baseline.fit, [f for f in frames if f.ok], tmp_path, diag)
    assert tmp_path / "unexplained_structure.png" in files
    assert "NOT consistent" in (tmp_path / "summary.md").read_text(encoding="utf-8")


@needs_sky_frames
def test_named_effects_are_significant_with_parameters_and_gain_on_held_out_frames(run):
    _, _, doc = run
    causes = {c["effect"]: c for c in doc["causes"]}
    assert {"centroid_pixel_phase", "atmospheric_refraction"} <= set(causes)
    assert set(causes) <= {"centroid_pixel_phase", "atmospheric_refraction", "proper_motion", "stellar_aberration"}
    for c in doc["causes"]:
        assert c["p_adjusted"] < 0.01, c["effect"]
        before, after = c["gain"]["heldout_pair_rms_arcsec"]
        assert after < before, c["effect"]  # named only when the held-out pair error drops ...
        g = c["gain"]
        assert g["heldout_gain_arcsec"] > g["heldout_gain_jackknife_arcsec"], c["effect"]  # ... by more than its jackknife error
        assert all(p["sigma"] > 0 for p in c["parameters"].values())
    # the S-curve corrected at the predicted centroid (issue 15): 0.73 ± 0.04 arcsec held out (0.14 ± 0.11 inverted at the measured one)
    g = causes["centroid_pixel_phase"]["gain"]
    assert g["heldout_gain_arcsec"] > max(0.4, 5 * g["heldout_gain_jackknife_arcsec"])
    pp = causes["centroid_pixel_phase"]["parameters"]
    assert pp["amp_u"]["value"] < -5 * pp["amp_u"]["sigma"] and pp["amp_v"]["value"] < -5 * pp["amp_v"]["sigma"]  # towards the pixel centre
    r0 = causes["atmospheric_refraction"]["parameters"]["R0"]
    assert 20 * ARCSEC < r0["value"] < 70 * ARCSEC and r0["value"] > 5 * r0["sigma"]  # 41 ± 5 arcsec
    for eid in ("proper_motion", "stellar_aberration"):  # parameter-free in section 8b: the fitted scale agrees with 1
        if eid in causes:
            s = causes[eid]["parameters"]["scale"]
            assert abs(s["value"] - 1) < 3 * s["sigma"], eid


@needs_sky_frames
def test_leave_one_frame_out_extended_model_wins_in_most_splits(run):
    _, _, doc = run
    cv = doc["cross_validation"]
    base, ext = cv["baseline"]["splits"], cv["extended"]["splits"]
    assert len(base) == len(ext) == 6
    wins = sum(e["pair_rms_arcsec"] < b["pair_rms_arcsec"] for b, e in zip(base, ext))
    assert wins >= 4  # measured: 6 of 6
    assert cv["extended"]["pair_rms_arcsec"] < cv["baseline"]["pair_rms_arcsec"] - 0.8  # 6.28 → 5.13 arcsec
    chain = [c["pair_rms_arcsec"] for c in cv["chain"]]
    assert all(b < a for a, b in zip(chain, chain[1:]))  # every named effect lowers the held-out error
    assert doc["baseline"]["intra_fov_rad"]["1"] == pytest.approx(cv["baseline"]["pair_rms_arcsec"] * ARCSEC)
    # the noise floor of the held-out stars: what their centroid σ alone gives (measured 4.35″; extended 1.18 × it)
    floor = cv["extended"]["noise_floor_pair_rms_arcsec"]
    assert 0 < floor < cv["extended"]["pair_rms_arcsec"] and cv["extended"]["to_noise_floor"] < 1.25


@needs_sky_frames
def test_effects_the_frames_cannot_see_are_listed_not_named(run):
    _, _, doc = run
    named = {c["effect"] for c in doc["causes"]}
    rows = {o["effect"]: o for o in doc["observability"]}
    assert set(doc["unobservable"]) == {e for e, o in rows.items() if o["power_max"] < 0.5}
    assert {"radial_distortion_high_order", "detector_tilt"} <= set(doc["unobservable"])  # absorbed by q1, q2, p1, p2
    assert not named & set(doc["unobservable"])
    for o in rows.values():
        assert o["unabsorbed_rms_px"] < o["signature_rms_px"] and "pair_rms_arcsec" in o["hidden_bias"]
    # single epoch: the attitudes and the camera absorb most of the 20" of annual aberration
    ab = {a["effect"]: a for a in doc["absorption"]}["stellar_aberration"]
    assert ab["signature_rms_px"] > 0.2 and ab["after_attitudes_and_camera_rms_px"] < 0.1 * ab["signature_rms_px"]


@needs_sky_frames
def test_zenith_from_the_nominal_pointing(run):
    _, _, doc = run
    site = doc["site"]
    assert site["frames"] == 6 and site["zenith_sigma_deg"] < 0.5
    assert 50 < site["latitude_deg"] < 54  # ~52.1 ± 0.06 (the frames' timestamp read as UTC: ESA ESTEC, 52.2° N)
    assert abs(site["mount_alt_offset_deg"]) < 3


@needs_sky_frames
def test_out_json_carries_the_diagnosis_fields_of_the_schema(run, tmp_path):
    import jsonschema

    _, _, doc = run
    text = json.dumps(doc, allow_nan=False)
    loaded = json.loads(text)
    assert loaded["format"] == "sky-calibration/1" and loaded["diagnosis_format"] == "multifov-diagnosis/1"
    jsonschema.validate({**loaded, "format": "multifov-diagnosis/1"}, json.loads(SCHEMA.read_text()))
    assert set(loaded["models"]["extended"]["camera_effects"] + loaded["models"]["extended"]["sky_effects"]) == \
        {c["effect"] for c in loaded["causes"]}


@needs_sky_frames
def test_evaluate_with_the_camera_fixed(run):
    from metrostand.plugins.sky.workflow import evaluate

    frames, _, doc = run
    ev = evaluate(frames, json.loads(json.dumps(doc)))
    assert ev["format"] == "sky-evaluation/1" and len(ev["frames"]) == 6
    assert ev["baseline"]["pair_rms_arcsec"] == pytest.approx(doc["baseline"]["pair_rms_arcsec"], rel=0.02)
    assert ev["extended"]["pair_rms_arcsec"] < ev["baseline"]["pair_rms_arcsec"]
    assert set(ev["extended"]["per_frame"]) == {f.name for f in frames}


# -- definitions --------------------------------------------------------------------------------------
def test_earth_velocity_against_erfa_epv00():
    """ERFA's own test value of eraEpv00 (MJD 53411.52501161 TDB, barycentric, AU/day)."""
    ref = np.array([-0.1091874268116823295e-1, -0.1246525461732861538e-1, -0.5404773180966231279e-2])
    v = earth_barycentric_velocity(2400000.5 + 53411.52501161)
    assert np.linalg.norm(v - ref) / np.linalg.norm(ref) < 1e-4  # measured 2.8e-5


def test_refraction_lifts_by_r0_cot_h_towards_the_zenith():
    from metrostand.plugins.sky.effects import atmospheric_refraction

    z = np.array([0.0, 0.0, 1.0])
    h = np.radians([20.0, 45.0, 70.0])
    s = np.column_stack([np.cos(h), np.zeros(3), np.sin(h)])

    frame = type("Frame", (), {"name": "f", "s": s})()
    eff = atmospheric_refraction([frame], {"f": z}, {})
    r0 = 60 * ARCSEC
    sp, ds = apparent(s, [eff.fields["f"]], np.array([r0]))
    lift = np.arcsin(sp[:, 2]) - h
    np.testing.assert_allclose(lift, r0 / np.tan(h), rtol=1e-3)
    assert np.allclose(sp[:, 1], 0)  # along the vertical circle
    eps = 1e-9
    num = (apparent(s, [eff.fields["f"]], np.array([r0 + eps]))[0] - sp) / eps
    np.testing.assert_allclose(ds[:, :, 0], num, atol=1e-6)


def test_aberration_and_proper_motion_definitions():
    from metrostand.plugins.sky.ephemeris import aberration_beta

    beta = aberration_beta(datetime(2019, 7, 29, 20, 47, 26))
    assert 19.8 < np.linalg.norm(beta) / ARCSEC < 20.8  # v/c of the Earth's orbit, ~20.2 arcsec in July
    apex = beta / np.linalg.norm(beta)
    side = np.cross(apex, [0.0, 0.0, 1.0])
    side /= np.linalg.norm(side)
    sp = apparent(side[None], [beta[None]], np.array([1.0]))[0][0]
    assert np.degrees(np.arccos(sp @ side)) * 3600 == pytest.approx(np.linalg.norm(beta) / ARCSEC, rel=1e-6)
    # Barnard's star (HIP 87937), ~10.4 arcsec/yr
    s0, found = hip2_directions(np.array([87937, 99999999]), 1991.25)
    s1, _ = hip2_directions(np.array([87937]), 2019.58)
    assert found.tolist() == [True, False]
    assert np.degrees(np.arccos(np.clip(s0[0] @ s1[0], -1, 1))) * 3600 == pytest.approx(10.39 * 28.33, rel=0.01)
