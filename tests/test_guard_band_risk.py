"""The false-accept risk of the IMU acceptance verdicts, measured: many IMUs whose true residuals lie just beyond
their data sheet's limits, each measured by the acceptance analysis (the base model fitted again, imu.md section 3)
on the acceptance run's own design and the stand's noise, judged by the shipped data sheet's w = U and by simple
acceptance (and the gyro bias by the fixed 0.5 deg/h the data sheet had before). ILAC-G8 §4.2.2: w = U (k = 2,
normal) keeps the rate below 2.5 %; simple acceptance accepts about half of them, a fixed w of about one u some
13 % (docs/verdicts.md)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from metrostand.limits import Limit, load_datasheet
from metrostand.plugins.imu.acceptance import BIAS_UNIT, fitted_residuals
from metrostand.plugins.imu.model import BASE_NAMES, ImuModel
from metrostand.plugins.imu.runlog import dataset_from_points
from metrostand.plugins.imu.simulate import Noise
from metrostand.session import run_procedure
from metrostand.verdict import judge

REPO = Path(__file__).resolve().parents[1]
ACCEPT = REPO / "procedures" / "imu_acceptance.yaml"
STAND = REPO / "procedures" / "stands" / "sim_imu.yaml"
SHEET = REPO / "procedures" / "datasheets" / "sim_mems_imu.yaml"
DRAWS = 200
BEYOND = 1.001  # the true residual 0.1 % beyond the limit: a nonconforming unit, as close to the limit as it gets
# the measurement and the value whose truth lies beyond the upper (+1) or lower (-1) limit; the others' truth is 0
MARGINAL = {"gyr_bias_residual_deg_h": ("z", 1), "acc_bias_residual_mg": ("x", -1), "acc_scale_residual_ppm": ("y", 1),
            "gyr_scale_residual_ppm": ("z", -1), "acc_misalignment_residual_mrad": ("xy", 1),
            "gyr_misalignment_residual_mrad": ("zx", -1)}


def calibration_for(truth: dict[str, float], residual: dict[str, tuple[str, float]]) -> dict[str, float]:
    """Calibrated base parameters (SI) against which the IMU of ``truth`` has the given true residuals
    (measurement -> (label, value in its unit)), the inverse of ``acceptance.residuals``."""
    cal = dict(truth)
    for name, (label, r) in residual.items():
        t = name[:3]
        if "_bias_" in name:
            cal[f"{t}.b_{label}"] = truth[f"{t}.b_{label}"] - r / BIAS_UNIT[t]
        elif "_scale_" in name:
            cal[f"{t}.s_{label}"] = truth[f"{t}.s_{label}"] / (1.0 + r * 1e-6)
        else:
            cal[f"{t}.n_{label}"] = truth[f"{t}.n_{label}"] - r * 1e-3
    return cal


@pytest.fixture(scope="module")
def design(tmp_path_factory):
    """The acceptance run's data set (its segments, angles, rates, sample times) and the stand's IMU settings."""
    result, _ = run_procedure(ACCEPT, STAND, out=tmp_path_factory.mktemp("risk") / "run.mcap", seed=3, echo=lambda s: None)
    stand = yaml.safe_load(STAND.read_text())
    ds = dataset_from_points(result.points, stand, (stand.get("nominal") or {}).get("imu"), "risk", test_fraction=0.0)
    return ds, stand["devices"]["imu"]["settings"]


def test_w_equal_u_keeps_false_accepts_below_2_5_percent_where_simple_acceptance_takes_half(design):
    ds, settings = design
    limits, _ = load_datasheet(SHEET)
    truth = {k: float(settings["truth"][k]) for k in BASE_NAMES}
    residual = {}
    for name, (label, side) in MARGINAL.items():
        limit = limits[name]
        assert limit.by_u, f"{name}: the shipped data sheet narrows by U"
        residual[name] = (label, BEYOND * (limit.high if side > 0 else limit.low))
    cal = calibration_for(truth, residual)
    simple = {n: Limit(n, lim.unit, lim.low, lim.high) for n, lim in limits.items()}
    clean = ImuModel([]).predict(np.array([truth[k] for k in BASE_NAMES]), ds.sample_rows())[0]
    noise = [Noise(**settings["noise"][t]) for t in ("acc", "gyr")]  # the stand's: white and bias instability
    fs = ds.sample_rate_hz
    grid = np.round((ds.t_s - ds.t_s[0]) * fs).astype(int)  # the run's samples on one continuous noise record
    rng = np.random.default_rng(20261221)
    accepted = {n: [0, 0] for n in MARGINAL}  # by w = U, by simple acceptance
    old = Limit("gyr_bias_residual_deg_h", "deg/h", -3.0, 3.0, "guarded_acceptance", 0.5)  # the former fixed w
    by_old = 0
    covered = {n: 0 for n in MARGINAL}  # |measured − true| ≤ U: is the stated u the real scatter?
    for _ in range(DRAWS):
        series = np.concatenate([n.series(int(grid[-1]) + 1, fs, rng) for n in noise], axis=1)
        ds.y = clean + series[grid]
        values, u = fitted_residuals(ds, cal)
        for name, (label, _) in MARGINAL.items():
            unc = {"u": u[name], "k": 2.0}
            accepted[name][0] += judge(name, limits[name].unit, values[name], limits[name], uncertainty=unc).outcome == "pass"
            accepted[name][1] += judge(name, limits[name].unit, values[name], simple[name]).outcome == "pass"
            covered[name] += abs(values[name][label] - residual[name][1]) <= 2.0 * u[name][label]
        by_old += judge(old.name, old.unit, values[old.name], old).outcome == "pass"
    rates = {n: (a / DRAWS, s / DRAWS, covered[n] / DRAWS) for n, (a, s) in accepted.items()}
    print("false-accept rate w = U, simple; coverage of ±U:", rates, "; gyro bias by w = 0.5 deg/h:", by_old / DRAWS)
    for name, (by_u, by_simple, coverage) in rates.items():
        assert 0.90 <= coverage <= 0.99, (name, rates[name])  # k = 2: 95.4 % if u is right
        assert by_u <= 0.05, (name, rates[name])  # 2.3 % expected; 0.05 is 3σ of 200 draws above it
        assert 0.35 <= by_simple <= 0.65, (name, rates[name])  # half of them, at the limit
    pooled = sum(a for a, _ in accepted.values()) / (DRAWS * len(MARGINAL))
    assert pooled < 0.025, rates
    assert by_old / DRAWS > 2 * rates["gyr_bias_residual_deg_h"][0] and by_old / DRAWS > 0.05, by_old  # w ≈ u bounds nothing
