"""The estimator: noise-free recovery, undetermined parameters, 1σ coverage, the JSON document."""
from __future__ import annotations

import json

import numpy as np
import pytest

from metrostand.plugins.multifov import protocols
from metrostand.plugins.multifov.estimator import UndeterminedParametersError, calibrate
from metrostand.plugins.multifov.model import Geometry
from metrostand.plugins.multifov.simulate import simulate_dataset, truth_model
from metrostand.validation import load_schema


@pytest.mark.parametrize("name", ["paper3", "dual"])
def test_noise_free_recovery_from_the_nominal_values(name):
    nominal, truth = protocols.builtin(name)
    ds = simulate_dataset(nominal, truth, frames_per_point=1, sigma_px=0.0, test_every=0)
    res = calibrate(ds)
    _, p_true = truth_model(ds.geometry(), truth)
    err = np.abs(res.p - p_true) / res.model.layout.scales()
    assert np.max(err) < 1e-7, res.model.layout.keys[int(np.argmax(err))]
    assert res.stage2.rms_px < 1e-9
    a, b = res.star()["alpha"]["value"], res.star()["beta"]["value"]
    assert abs(b - np.deg2rad(truth["beta_deg"])) < 1e-12
    assert abs(a - np.deg2rad(truth["alpha_deg"])) < 1e-9


def test_structure_angles_are_the_truth_and_closest_to_nominal():
    nominal, truth = protocols.builtin("paper3")
    ds = simulate_dataset(nominal, truth, frames_per_point=1, sigma_px=0.0, step_deg=1.0, test_every=0)
    res = calibrate(ds)
    model, p_true = truth_model(ds.geometry(), truth)
    for key, s in res.structure().items():
        k = int(key.split("->")[0])
        m_true = model.fov_rotation(p_true, 1) @ model.fov_rotation(p_true, k).T
        assert np.allclose(s["matrix"], m_true, atol=1e-10)
        nom = np.rad2deg(res.structure_nominal(k))
        got = np.array([s["euler_deg"][a] for a in ("yaw", "pitch", "roll")])
        assert np.all(np.abs(got - nom) < 1.0)  # the branch near the nominal, not the mirrored one


def _small(seed: int, **kw):
    nominal, truth = protocols.builtin("paper3")
    return simulate_dataset(nominal, truth, frames_per_point=1, seed=seed, step_deg=1.0, **kw), truth


def test_one_line_track_names_the_undetermined_parameters():
    ds, _ = _small(1)
    obs = ds.points()
    line = obs.subset(np.abs(obs.angles_deg[:, 1]) < 1e-9)  # the middle axis never moves
    with pytest.raises(UndeterminedParametersError) as e:
        calibrate((line, ds.geometry(), ds.nominal_values()))
    assert "yaw[1]" in e.value.names and "x0[1]" in e.value.names
    assert "cannot determine" in str(e.value)


def test_fov_without_points_and_too_few_points():
    ds, _ = _small(2)
    obs = ds.points()
    with pytest.raises(UndeterminedParametersError) as e:
        calibrate((obs.subset(obs.fov == 1), ds.geometry(), ds.nominal_values()))
    assert "f[2]" in e.value.names and "roll[3]" in e.value.names and "no points in FOV 2, 3" in str(e.value)
    with pytest.raises(UndeterminedParametersError) as e:
        calibrate((obs.subset(np.isin(obs.point, [0, 1])), ds.geometry(), ds.nominal_values()))
    assert "too few points" in str(e.value)


def test_single_fov_sensor_is_determined():
    """A sensor with one FOV is identifiable (the turntable fixes the star); it just has no structure."""
    ds, _ = _small(3)
    obs = ds.points()
    g = ds.geometry()
    one = Geometry(g.pixel_pitch_mm, g.image_size_px, (1,), g.axes, g.star_ref)
    res = calibrate((obs.subset(obs.fov == 1), one, ds.nominal_values()))
    assert res.structure() == {} and res.stage2.chi2_dof < 2


def test_one_sigma_intervals_cover_the_truth_68_percent():
    hits, total = 0, 0
    for seed in range(100):
        ds, truth = _small(100 + seed, test_every=0)
        res = calibrate(ds)
        _, p_true = truth_model(ds.geometry(), truth)
        f = res.stage2.free
        z = np.abs(res.p[f] - p_true[f]) / res.stage2.sigma[f]
        hits += int(np.sum(z <= 1.0))
        total += z.size
    assert abs(hits / total - 0.6827) < 0.05, hits / total


def test_json_document_validates_against_the_schema():
    import jsonschema

    ds, _ = _small(4)
    doc = calibrate(ds).to_json_dict()
    jsonschema.Draft202012Validator(load_schema("multifov-calibration-1.schema.json")).validate(json.loads(json.dumps(doc)))
    assert set(doc["parameters"]["fovs"]["2"]) >= {"yaw", "pitch", "roll", "f", "x0", "y0", "q1", "q2", "p1", "p2"}
    assert set(doc["structure"]) == {"2->1", "3->1"} and set(doc["metrics"]["inter_fov_rad"]) == {"1-2", "1-3", "2-3"}
    assert all(v < 1e-5 for v in doc["metrics"]["intra_fov_rad"].values())
    c = np.array(doc["correlation"]["matrix"])
    assert np.allclose(np.diag(c), 1.0) and np.allclose(c, c.T)


def test_simulate_track_options_and_truth_referenced_metrics(tmp_path):
    import jsonschema

    from metrostand.cli import main
    from metrostand.plugins.multifov.dataset import read_dataset

    assert main(["simulate", str(tmp_path / "ds"), "--builtin", "dual", "--step", "1", "--frames", "2", "--seed", "3",
                 "--inner-stations", "2", "--order", "shuffled", "--revisits", "3"]) == 0
    ds = read_dataset(tmp_path / "ds" / "dataset.yaml")
    pts = ds.points()
    assert len(pts) == 2 * (2 * 81 + 3) and len(np.unique(np.round(pts.angles_deg[pts.fov == 1, 2], 6))) == 2
    assert main(["calibrate", str(tmp_path / "ds" / "dataset.yaml"), "--json", str(tmp_path / "out.json")]) == 0
    doc = json.loads((tmp_path / "out.json").read_text())
    jsonschema.Draft202012Validator(load_schema("multifov-calibration-1.schema.json")).validate(doc)
    truth = doc["metrics"]["truth_reference"]
    assert set(truth["inter_fov_rad"]) == {"1-2"} and 0 < truth["intra_fov_rad"]["1"] < 1e-4


def test_nearly_degenerate_candidate_is_named_not_given_nan_sigma():
    from metrostand.plugins.effects.axis_nonorthogonality import AxisNonorthogonality

    ds, _ = _small(2)  # one inner-axis angle per FOV: eps_mi is absorbed by the FOV rotations
    with pytest.raises(UndeterminedParametersError) as e:
        calibrate(ds, [AxisNonorthogonality()])
    assert "axis_nonorthogonality.eps_mi" in e.value.names and "relative singular value" in str(e.value)


def test_linearity_check_flags_a_grid_too_small_for_its_sigma():
    """On the paper's grid the cost at ±1σ along the covariance's axes is close to quadratic; on a ±2° dual-FOV
    grid of 3-frame points (where one parameter was once 6σ from the truth) it is not, and the check says so."""
    nominal, truth = protocols.builtin("paper3")
    good = calibrate(simulate_dataset(nominal, truth, frames_per_point=5, step_deg=0.5, seed=3)).linearity()
    assert good["reliable"] and 0.8 < good["delta_chi2_at_1sigma"][0] <= good["delta_chi2_at_1sigma"][1] < 1.2, good
    nominal, truth = protocols.builtin("dual")
    bad = calibrate(simulate_dataset(nominal, truth, frames_per_point=3, half_width_deg=2.0, step_deg=0.5, seed=26)).linearity()
    assert not bad["reliable"] and bad["max_deviation"] > 1.0, bad
    assert len(bad["worst_direction"]) == 3


def test_the_fit_runs_on_one_blas_thread_whatever_the_caller_set():
    """The estimator's products are small: more BLAS threads only add wake-up cost (20x on a 3-FOV solve)."""
    from threadpoolctl import threadpool_info, threadpool_limits

    from metrostand.plugins.multifov.model import MultiFovModel

    seen = []

    class Watched(MultiFovModel):
        def blocks(self, p, obs, jac=False):
            seen.append({i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"})
            return super().blocks(p, obs, jac)

    nominal, truth = protocols.builtin("dual")
    ds = simulate_dataset(nominal, truth, frames_per_point=1, step_deg=2.0, seed=1)
    obs, geometry, nom = ds.points(), ds.geometry(), ds.nominal_values()
    model = Watched(geometry)
    from metrostand.plugins.multifov.estimator import fit, stage_keys
    from metrostand.plugins.multifov.model import PINHOLE_FOV_NAMES

    def threads() -> dict[str, int]:  # per BLAS library (OpenCV brings an OpenBLAS of its own, fixed at 1)
        return {i["filepath"]: i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"}

    with threadpool_limits(limits=2, user_api="blas"):
        before = threads()
        fit(model, obs, model.vector(fovs=nom), stage_keys(model, PINHOLE_FOV_NAMES))
        after = threads()
    assert 2 in before.values()
    assert seen and all(s == {1} for s in seen), seen
    assert after == before  # the caller's setting is back
