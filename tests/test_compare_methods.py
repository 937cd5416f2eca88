"""compare-methods: the paper's Table 3 in simulation (turntable method vs conventional two-step method)."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from metrostand.cli import main
from metrostand.plugins.compare.atmosphere import ARCSEC, refract, refraction_constant
from metrostand.plugins.compare.methods import FORMAT, REFERENCES, CompareConfig, LabProtocol, run
from metrostand.plugins.compare.sky_model import SkyStructureModel
from metrostand.plugins.multifov.estimator import EstimatorGroups, EstimatorLayout, EstimatorModel
from metrostand.plugins.compare.sky_sim import SkyErrors, fit_structure, simulate_sky
from metrostand.plugins.multifov import protocols
from metrostand.plugins.multifov.simulate import geometry_of, truth_model

SMALL_LAB = LabProtocol(frames_per_point=5, half_width_deg=4.0, step_deg=1.0, test_every=3)
SMALL_ARGS = ["--frames", "5", "--step", "1", "--test-every", "3", "--sky-frames", "4", "--stars", "20", "--workers", "1"]


def _sensor(name: str):
    nominal, truth = protocols.builtin(name)
    model, p = truth_model(geometry_of(nominal), truth)
    start = {int(f["id"]): tuple(np.deg2rad([f["yaw_deg"], f["pitch_deg"], f["roll_deg"]])) for f in nominal["sensor"]["fovs"]}
    return model, p, start


def test_refraction_is_r0_tan_z_and_lifts_towards_the_zenith() -> None:
    zenith = np.array([0.0, 0.0, 1.0])
    zd = np.deg2rad([10.0, 30.0, 50.0])
    s = np.column_stack([np.sin(zd), np.zeros(3), np.cos(zd)])
    app = refract(s, zenith, 58.3 * ARCSEC)
    lift = np.arccos(app[:, 2]) - zd
    np.testing.assert_allclose(-lift, 58.3 * ARCSEC * np.tan(zd), rtol=1e-9)
    np.testing.assert_allclose(app[:, 1], 0.0, atol=1e-15)
    assert refraction_constant(1013.25, 10.0) / ARCSEC == pytest.approx(58.2, abs=0.1)


def test_sky_model_jacobian_matches_finite_differences() -> None:
    model, p, start = _sensor("paper3")
    sky = simulate_sky(model, p, SkyErrors(frames=2, stars_per_fov=5), np.random.default_rng(3))
    sm = SkyStructureModel(model, p, model.fov_rotation(p, 1), sky.start, sky.frame, sky.fov, sky.s_pred)
    obs = sm.observations()
    # the estimator's declared model interface (estimator.EstimatorModel), for both models it fits
    for m in (sm, model):
        assert isinstance(m, EstimatorModel) and isinstance(m.layout, EstimatorLayout) and isinstance(m.geometry, EstimatorGroups)
    q = sm.vector({k: start[k] for k in (2, 3)}) + 1e-3 * np.random.default_rng(4).standard_normal(sm.layout.size)
    for j, rows, cols, value, d in sm.blocks(q, obs, jac=True):
        for c_local, c in enumerate(cols):
            h = 1e-7
            a, b = q.copy(), q.copy()
            a[c] += h
            b[c] -= h
            num = (sm.blocks(a, obs)[j][3] - sm.blocks(b, obs)[j][3]) / (2 * h)
            np.testing.assert_allclose(d[c_local].T, num, rtol=1e-5, atol=1e-4)


@pytest.mark.parametrize("name", ["paper3", "dual"])
def test_noise_free_vacuum_sky_recovers_the_structure(name: str) -> None:
    model, p, start = _sensor(name)
    quiet = SkyErrors(frames=5, stars_per_fov=20, atmosphere=False, catalogue_mas=0.0, centroid_sigma_px=0.0)
    sky = simulate_sky(model, p, quiet, np.random.default_rng(5))
    sm, res = fit_structure(model, p, sky, 0.05, {k: start[k] for k in model.geometry.fov_ids[1:]})
    first = model.geometry.fov_ids[0]
    for k in model.geometry.fov_ids[1:]:
        err = sm.structure(res.p, k) @ (model.fov_rotation(p, first) @ model.fov_rotation(p, k).T).T
        assert np.max(np.abs(err - np.eye(3))) < 1e-7


def test_command_runs_end_to_end_with_documented_json(tmp_path, capsys) -> None:
    out = tmp_path / "cmp.json"
    assert main(["compare-methods", "--geometry", "dual", "--trials", "2", "--seed", "3", "--json", str(out), *SMALL_ARGS]) == 0
    printed = capsys.readouterr().out
    assert "single FOV" in printed and "between FOVs" in printed and "59.34 %" in printed
    doc = json.loads(out.read_text())
    assert doc["format"] == FORMAT
    assert doc["wall_seconds"] > 0 and set(doc["summary"]["r0_true_arcsec"]) == {"mean", "std"}
    assert doc["config"]["geometry"] == "dual" and doc["config"]["trials"] == 2 and doc["config"]["seed"] == 3
    assert set(doc["paper"]) >= {"turntable", "conventional", "reduction_pct"}
    for ref in REFERENCES:
        s = doc["summary"][ref]
        for method in ("turntable", "conventional"):
            for kind in ("intra_rad", "inter_rad"):
                assert math.isfinite(s[method][kind]["mean"]) and s[method][kind]["mean"] > 0
                assert s[method][kind]["std"] >= 0
        for kind in ("intra", "inter"):
            assert math.isfinite(s["reduction"][kind]["of_means_pct"])
            assert set(s["reduction"][kind]["per_trial_pct"]) == {"mean", "std"}
        assert s["sky_excess_inter_rad"]["mean"] >= 0
    assert len(doc["trials"]) == 2
    for r in doc["trials"]:
        assert r["sky_fit"]["converged"] and r["test_points"] > 0 and r["sky_stars"] == 4 * 2 * 20
        assert set(r["atmosphere"]) == {"pressure_hpa", "temperature_c", "r0_true_arcsec", "r0_assumed_arcsec"}
        for method in ("turntable", "conventional"):
            assert set(r[method]["true_star"]["inter_fov_rad"]) == {"1-2"}
            assert set(r[method]["own_star"]["intra_fov_rad"]) == {"1", "2"}


def test_without_atmosphere_and_with_many_stars_the_methods_agree() -> None:
    """The fairness check: a perfect sky (vacuum, no catalogue error, thousands of stars) brings the
    conventional method's inter-FOV error, against the true reference angles, down to the turntable
    method's (or below: the sky then knows the structure exactly, up to the lab intrinsics); the
    atmosphere makes it several times worse."""
    lab = LabProtocol(frames_per_point=10, half_width_deg=4.0, step_deg=0.5, test_every=5)
    vacuum = SkyErrors(frames=4, stars_per_fov=2000, atmosphere=False, catalogue_mas=0.0)
    s = run(CompareConfig("dual", trials=2, seed=2, lab=lab, sky=vacuum), workers=1)["summary"]["true_star"]
    tt, conv = s["turntable"]["inter_rad"]["mean"], s["conventional"]["inter_rad"]["mean"]
    assert conv < 1.2 * tt
    intra_tt, intra_conv = s["turntable"]["intra_rad"]["mean"], s["conventional"]["intra_rad"]["mean"]
    assert intra_conv == pytest.approx(intra_tt, rel=0.05)  # the same lab frames: intrinsics of the same quality
    assert conv < 1.5 * intra_conv  # between FOVs only the intrinsics' error is left
    night = run(CompareConfig("dual", trials=2, seed=2, lab=lab, sky=SkyErrors(frames=4, stars_per_fov=20)), workers=1)
    assert night["summary"]["true_star"]["conventional"]["inter_rad"]["mean"] > 3 * conv
