"""``metrostand calibrate`` on IMU data checks its result as it does a star sensor's (plugins/imu/checks.py): each
triad's χ²/dof inside its 99.9 % band and no gross outlier sample, else exit status 3 with the reason first."""
from __future__ import annotations

import dataclasses
import json

import jsonschema
import numpy as np
import pytest

from metrostand.cli import main
from metrostand.plugins.imu.dataset import write_dataset
from metrostand.plugins.imu.simulate import design, simulate, true_parameters
from metrostand.validation import load_schema

TRUTH = true_parameters(np.random.default_rng(7))
DESIGN = design("positions24_rates", static_s=2.0, rate_s=1.0)


def _calibrate(ds, tmp_path, capsys):
    path = write_dataset(ds, tmp_path / "ds")
    code = main(["calibrate", str(path), "--json", str(tmp_path / "c.json")])
    doc = json.loads((tmp_path / "c.json").read_text())
    jsonschema.Draft202012Validator(load_schema("imu-calibration-1.schema.json")).validate(doc)
    return code, capsys.readouterr().out.splitlines(), doc


@pytest.mark.parametrize("stated_noise", [True, False])
def test_clean_data_pass_both_checks(tmp_path, capsys, stated_noise):
    ds = simulate(DESIGN, TRUTH, fs=100.0, seed=3)
    if not stated_noise:  # the noise from the statics' scatter, as for a data set without `noise`
        ds = dataclasses.replace(ds, noise=None, _cache={})
    code, out, doc = _calibrate(ds, tmp_path, capsys)
    c = doc["checks"]
    assert code == 0 and c["ok"] and not out[0].startswith("metrostand calibrate: SUSPECT"), out
    for t in ("acc", "gyr"):
        lo, hi = c["chi2"][t]["band"]
        assert c["chi2"][t]["checked"] and lo < c["chi2"][t]["chi2_dof"] < hi and c["chi2"][t]["dof"] == 519
        assert ("descriptor" if stated_noise else "static scatter") in c["chi2"][t]["sigma_from"]
    assert c["outliers"]["count"] == 0 and c["outliers"]["samples"][0]["chi2"] < c["outliers"]["threshold_chi2"]


def test_an_unmodelled_effect_fails_the_band_and_exits_3(tmp_path, capsys):
    """g-sensitivity is not in the base model: the gyro rows cannot be fitted to their noise."""
    ds = simulate(DESIGN, TRUTH, fs=100.0, seed=3, effects=[{"id": "g_sensitivity", "gyr.g_xx": 2e-4, "gyr.g_yz": -2e-4}])
    code, out, doc = _calibrate(ds, tmp_path, capsys)
    c = doc["checks"]["chi2"]
    assert code == 3 and not doc["checks"]["ok"]
    assert c["acc"]["ok"] and not c["gyr"]["ok"] and c["gyr"]["chi2_dof"] > c["gyr"]["band"][1]
    assert out[0].startswith("metrostand calibrate: SUSPECT RESULT: gyr χ²/dof ") and "above: the model does not" in out[0]
    assert "acc χ²/dof" not in out[0] and "metrostand diagnose" in out[0]


def test_a_spike_is_a_gross_outlier_named_first(tmp_path, capsys):
    ds = simulate(DESIGN, TRUTH, fs=100.0, seed=3)
    i = int(np.flatnonzero((ds.kind == "static") & (ds.role == "cal"))[150])
    y = ds.y.copy()
    y[i, 0] += 0.5  # 100 σ of the accelerometer's white noise on one sample
    code, out, doc = _calibrate(dataclasses.replace(ds, y=y, _cache={}), tmp_path, capsys)
    o = doc["checks"]["outliers"]
    assert code == 3 and o["count"] == 1 and o["samples"][0]["sample"] == i
    assert out[0].startswith("metrostand calibrate: SUSPECT RESULT:")
    assert f"1 sample beyond χ² {o['threshold_chi2']:.1f} (6 outputs): sample {i} ({ds.segment[i]}," in out[0]
