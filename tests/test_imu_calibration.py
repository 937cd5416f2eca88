"""The IMU model's analytic Jacobian, the 24-parameter calibration against its truth and bound, the
imu-calibration/1 document, the inverse, the CLI's dispatch by the data's format, the Allan deviation."""
from __future__ import annotations

import json

import jsonschema
import numpy as np
import pytest

from metrostand.cli import main
from metrostand.plugins.imu import montecarlo
from metrostand.plugins.imu.calibrate import calibrate, calibrated
from metrostand.plugins.imu.dataset import write_dataset
from metrostand.plugins.imu.effects import EFFECTS, draw
from metrostand.plugins.imu.model import BASE_NAMES, ImuModel
from metrostand.plugins.imu.simulate import Noise, design, simulate, true_parameters
from metrostand.validation import load_schema

TRUTH = true_parameters(np.random.default_rng(7))


@pytest.fixture(scope="module")
def sim():
    return simulate(design("positions24_rates", static_s=2.0, rate_s=1.0), TRUTH, fs=100.0, seed=3)


def test_jacobian_matches_differences_with_every_effect(sim):
    rows = sim.rows()[0].subset(np.arange(0, len(sim.rows()[0]), 7))
    effects = [EFFECTS[e]() for e in sorted(EFFECTS)]
    model = ImuModel(effects)
    rng = np.random.default_rng(2)
    p = np.array([TRUTH[k] for k in BASE_NAMES]
                 + [v for e in sorted(EFFECTS) for v in draw(e, rng, rows).values()])
    y, J = model.predict(p, rows, jac=True)
    h = 1e-6 * np.maximum(1.0, np.abs(p))
    num = np.stack([(model.predict(p + h[k] * np.eye(len(p))[k], rows)[0] - model.predict(p - h[k] * np.eye(len(p))[k], rows)[0])
                    / (2 * h[k]) for k in range(len(p))], axis=2)
    assert J.shape == num.shape
    np.testing.assert_allclose(J, num, rtol=1e-5, atol=1e-7 * np.abs(num).max())


def test_calibration_recovers_truth_within_its_sigma(sim, tmp_path):
    res, doc = calibrate(sim)
    z = np.array([(doc["parameters"][k]["value"] - TRUTH[k]) / doc["parameters"][k]["sigma"] for k in BASE_NAMES])
    assert np.all(np.abs(z) < 4.0), dict(zip(BASE_NAMES, z.round(2)))
    for t in ("acc", "gyr"):  # χ² within its two-sided 99.9 % band on 519 dof
        assert 0.8 < doc["metrics"]["chi2_dof"][t] < 1.21
    for k in BASE_NAMES:  # the stated σ is the bound: the noise was given
        assert doc["parameters"][k]["sigma"] == pytest.approx(doc["parameters"][k]["crb_sigma"])
    jsonschema.Draft202012Validator(load_schema("imu-calibration-1.schema.json")).validate(json.loads(json.dumps(doc)))
    corr = np.array(doc["correlation"]["matrix"])
    np.testing.assert_allclose(np.diag(corr), 1.0)
    # the inverse a user applies: raw outputs back to the specific force and rate the table gave
    sr = sim.sample_rows()
    static = sim.kind == "static"
    u = calibrated(sim, res.p)
    err = u[static, :3].mean(axis=0) - sr.u_acc[static].mean(axis=0)
    assert np.all(np.abs(err) < 1e-3)
    C = np.array(doc["inverse"]["acc"]["C"])
    np.testing.assert_allclose((sim.y[:5, :3] - doc["inverse"]["acc"]["b"]) @ C.T, u[:5, :3], rtol=1e-12)


def test_cli_dispatches_on_the_format_line(sim, tmp_path, capsys):
    path = write_dataset(sim, tmp_path / "ds")
    for target in (path, path.parent):  # the descriptor or its folder
        out = tmp_path / "cal.json"
        assert main(["calibrate", str(target), "--json", str(out), "--report", str(tmp_path / "rep")]) == 0
        doc = json.loads(out.read_text())
        assert doc["format"] == "imu-calibration/1" and set(BASE_NAMES) <= set(doc["parameters"])
    assert (tmp_path / "rep" / "residuals.png").stat().st_size > 1000
    assert (tmp_path / "rep" / "allan.png").stat().st_size > 1000
    assert "| acc.s_x |" in (tmp_path / "rep" / "summary.md").read_text()
    assert main(["calibrate", str(path), "--json", str(out), "--effect", "no_such"]) == 2
    assert "not an IMU effect" in capsys.readouterr().err


def test_undetermined_parameters_are_named(tmp_path, capsys):
    ds = simulate(design("faces6", static_s=0.5), TRUTH, fs=100.0)  # no rates: the gyro scales are undetermined
    path = write_dataset(ds, tmp_path / "ds")
    assert main(["calibrate", str(path), "--json", str(tmp_path / "c.json")]) == 2
    err = capsys.readouterr().err
    assert "cannot determine" in err and "gyr.s_x" in err and "acc.s_x" not in err
    assert err.endswith(" — add positions or rates that reveal them, or hold them with --fixed\n") and len(err.splitlines()) == 1
    from metrostand.plugins.multifov.estimator import UndeterminedParametersError

    with pytest.raises(UndeterminedParametersError) as info:  # the star sensor's error, named for the data set
        main(["calibrate", str(path.parent), "--json", str(tmp_path / "c.json"), "--debug"])
    assert info.value.file == path and "gyr.s_x" in info.value.names and "acc.s_x" not in info.value.names


def test_monte_carlo_few_trials():
    doc = montecarlo.run(24, seed=2, workers=1)
    ratios = [r["rmse_over_crlb"] for r in doc["parameters"].values()]
    assert max(ratios) < 1.6 and 0.85 < np.mean(ratios) < 1.15  # 24 trials: each ratio scatters by ~15 %
    assert 0.55 < doc["coverage_pooled"] < 0.8


def test_allan_deviation_finds_the_white_noise_and_random_walk():
    from metrostand.plugins.imu.allan import allan_report

    fs, white, walk = 50.0, 2e-3, 2e-4
    ds = simulate(design("single", static_s=4000.0), TRUTH, fs=fs, noise=(Noise(0.01, random_walk=walk), Noise(white)), seed=4)
    rep = allan_report(ds)
    for a in "xyz":
        g = rep["axes"][f"gyr_{a}"]
        assert g["N"] == pytest.approx(white / np.sqrt(fs) * np.rad2deg(1) * 60, rel=0.1)  # deg/√h
        assert g["K"] is None  # white only: the record never turns up
        acc = rep["axes"][f"acc_{a}"]
        assert acc["K"] == pytest.approx(walk * 60, rel=0.5)  # m/s²/√h
    assert rep["units"]["gyr"] == {"N": "deg/√h", "B": "deg/h", "K": "deg/h/√h"}
