"""The IMU diagnosis: each catalogue effect hidden alone (two random draws) is named exactly and recovered
within 3σ with a measured gain on a procedure that reveals it, and listed as unobservable, with the bias it
hides, on one that cannot; clean data give no cause."""
from __future__ import annotations

import json

import numpy as np
import pytest

from metrostand.cli import main
from metrostand.plugins.imu.dataset import write_dataset
from metrostand.plugins.imu.diagnose import ImuProblem, diagnose
from metrostand.plugins.imu.effects import draw
from metrostand.plugins.imu.model import BASE_NAMES
from metrostand.plugins.imu.simulate import design, simulate, true_parameters

TRUTH = true_parameters(np.random.default_rng(1))
SHAPE = {"held": [k for k in BASE_NAMES if ".s_" in k or ".n_" in k]}  # scales and misalignments from a previous calibration
GYRO_SHAPE = [k for k in SHAPE["held"] if k.startswith("gyr")]
REVEAL = "positions24_rates"
# the procedure that cannot see each effect, and the base parameters it does not calibrate (held at the truth)
CANNOT = {"g_sensitivity": ("single", SHAPE["held"]), "scale_factor_nonlinearity": ("single", SHAPE["held"]),
          "earth_rate": ("single", SHAPE["held"]), "lever_arm": ("positions24", GYRO_SHAPE),
          "time_offset": ("positions24", GYRO_SHAPE), "segment_orientation": ("faces6", GYRO_SHAPE)}


# the triads whose test residuals each effect changes on the revealing procedure (its signature: gyro outputs for
# g-sensitivity and Earth rate, the specific force for lever arm, segment tilts and — at constant rates, where
# only gravity turns in the IMU — time offset, both for the scale-factor non-linearity)
ACTS = {"g_sensitivity": {"gyr"}, "earth_rate": {"gyr"}, "lever_arm": {"acc"}, "segment_orientation": {"acc"},
        "time_offset": {"acc"}, "scale_factor_nonlinearity": {"acc", "gyr"}}
GAIN = 0.95  # a cause lowers the test RMS of each triad it acts on by at least 5 % (measured: 0.004-0.90)


def _design(name):
    return design(name, static_s=2.0, rate_s=1.0)


@pytest.mark.parametrize("draw_seed", [11, 12])
@pytest.mark.parametrize("eid", sorted(CANNOT))
def test_effect_named_recovered_and_unobservable_elsewhere(eid, draw_seed):
    des = _design(REVEAL)
    values = draw(eid, np.random.default_rng(draw_seed), simulate(des, TRUTH, fs=100.0).rows()[0])
    ds = simulate(des, TRUTH, fs=100.0, seed=draw_seed, effects=[{"id": eid, **values}])
    d = diagnose(ImuProblem(ds))
    assert [c["effect"] for c in d["causes"]] == [eid]
    cause = d["causes"][0]
    for name, v in values.items():
        p = cause["parameters"][name]
        assert abs(p["value"] - v) < 3 * p["sigma"], (name, p, v)
    for triad in ("acc", "gyr"):  # the gain is on the samples the fit did not use, per triad (units differ)
        before, after = cause["gain"][f"test_rms_{triad}"]
        if triad in ACTS[eid]:
            assert after < GAIN * before, (triad, before, after)
        else:  # the other triad's fit is untouched
            assert after == pytest.approx(before, rel=1e-6), (triad, before, after)
    assert cause["p_adjusted"] < 0.01 and "Δχ²" in cause["evidence"]

    name, held = CANNOT[eid]
    des2 = _design(name)
    values2 = draw(eid, np.random.default_rng(draw_seed), simulate(des2, TRUTH, fs=100.0).rows()[0])
    ds2 = simulate(des2, TRUTH, fs=100.0, seed=draw_seed, effects=[{"id": eid, **values2}])
    d2 = diagnose(ImuProblem(ds2, held, dict(TRUTH)))
    assert eid not in [c["effect"] for c in d2["causes"]]
    assert eid in d2["unobservable"]
    row = next(r for r in d2["observability"] if r["effect"] == eid)
    assert row["hidden_bias"]["largest"] and row["reveal_hint"]


@pytest.mark.parametrize("eid", sorted(CANNOT))
def test_hidden_bias_is_the_base_fits_error(eid):
    """The bias an unobservable effect hides, as the diagnosis states it (the effect at its stated size), is what
    the base fit of data carrying the effect at that size gets wrong: each listed parameter within 3σ of its
    actual error (measured: 1.7σ at most; where the procedure gives the effect no signal at all, e.g. a lever
    arm on statics, both are 0 within the noise)."""
    from metrostand.plugins.imu.effects import stated

    name, held = CANNOT[eid]
    des = _design(name)
    values = stated(eid, simulate(des, TRUTH, fs=100.0).rows()[0])
    ds = simulate(des, TRUTH, fs=100.0, seed=21, effects=[{"id": eid, **values}])
    problem = ImuProblem(ds, held, dict(TRUTH))
    d = diagnose(problem)
    assert eid in d["unobservable"]
    base = problem.fit([], None)
    listed = next(r for r in d["observability"] if r["effect"] == eid)["hidden_bias"]["largest"]
    assert listed
    for h in listed:
        actual = base.value(h["parameter"]) - TRUTH[h["parameter"]]
        assert abs(actual - h["bias"]) < 3 * h["sigma"], (h, actual)


def test_outliers_are_named_and_rejected():
    ds = simulate(_design(REVEAL), TRUTH, fs=100.0, seed=5, effects=[{"id": "outliers", "count": 6, "size_sigma": 40.0}])
    d = diagnose(ImuProblem(ds))
    assert [c["effect"] for c in d["causes"]] == ["outliers"]
    assert d["causes"][0]["parameters"]["n_rejected"]["value"] == 6


def test_clean_data_give_no_cause(tmp_path):
    for seed in range(3):
        ds = simulate(_design(REVEAL), TRUTH, fs=100.0, seed=100 + seed)
        d = diagnose(ImuProblem(ds))
        assert d["causes"] == [] and d["unobservable"] == []
    path = write_dataset(ds, tmp_path / "ds")
    out = tmp_path / "d.json"
    assert main(["diagnose", str(path), "--json", str(out), "--report", str(tmp_path / "rep")]) == 0
    doc = json.loads(out.read_text())
    assert doc["format"] == "imu-diagnosis/1" and {"baseline", "extended", "causes", "unobservable"} <= set(doc)
    assert (tmp_path / "rep" / "diagnosis.md").is_file()


def test_a_candidate_not_nested_with_the_base_is_not_testable_not_p_1():
    """The Earth rate has no latitude at which it vanishes: on data without it the fit with it is worse than the base
    (QA finding 14: Δχ² = −326.6 reported as p = 1). It is reported as not testable, with the reason and no p."""
    ds = simulate(_design(REVEAL), TRUTH, fs=100.0, seed=101)
    d = diagnose(ImuProblem(ds))
    row = next(r for r in d["candidates"] if r["effect"] == "earth_rate" and r["step"] == 1)
    assert row["delta_chi2"] < 0 and row["nested"] is False
    assert row["status"].startswith("not testable: earth_rate is not nested with the current model")
    assert f"Δχ² = {row['delta_chi2']:.1f} < 0" in row["status"]
    assert row["p_adjusted"] is None and row["log10_p"] is None and row["verdict"] == ""
    fitted = [r for r in d["candidates"] if r["status"] == "fitted"]
    assert fitted and all(r["delta_chi2"] >= 0 and r["p_adjusted"] is not None for r in fitted)


def test_the_bonferroni_family_is_the_candidates_tested():
    """Not applicable, undetermined and not testable candidates have no p: they are no hypotheses of their step's
    Bonferroni family (they were counted: here the not-testable Earth rate made the family 7, not 6)."""
    d = diagnose(ImuProblem(simulate(_design(REVEAL), TRUTH, fs=100.0, seed=101)))
    last = max(r["step"] for r in d["candidates"])
    rows = [r for r in d["candidates"] if r["step"] == last]
    tested = [r for r in rows if r["status"] == "fitted"]
    assert 0 < len(tested) < len(rows) and any(r["status"].startswith("not testable") for r in rows)
    assert d["selection"]["family_size_last_step"] == len(tested)
    for r in tested:
        assert r["p_adjusted"] == pytest.approx(min(1.0, 10 ** r["log10_p"] * len(tested)), rel=1e-9), r


def test_hand_held_effects_are_not_applicable_in_the_json_and_the_one_line_output(tmp_path):
    """Effects that need a turntable are "not applicable" on hand-held data: the JSON lists them under
    ``not_applicable``, not ``unobservable``, and the one-line output says the same."""
    from metrostand.plugins.imu.dataset import read_dataset

    sim = simulate(design("faces6", static_s=0.5), TRUTH, fs=100.0, seed=3)
    rows = sim.rows()[0]
    sim.segments = {str(s): {"up_B": (u / np.linalg.norm(u)).tolist()} for s, u in zip(rows.segment, rows.u_acc)}
    sim.angles_deg[:] = np.nan
    sim.rates_dps[:] = np.nan
    hand = read_dataset(write_dataset(sim, tmp_path / "hand"))  # the same samples, without the table
    assert not hand.on_table
    held = [k for k in BASE_NAMES if k.startswith("gyr.") and ".b_" not in k]
    d = diagnose(ImuProblem(hand, held, dict(TRUTH)))
    needs_table = {"earth_rate", "lever_arm", "time_offset"}
    assert set(d["not_applicable"]) == needs_table and not needs_table & set(d["unobservable"])
    rows = {r["effect"]: r for r in d["observability"]}
    assert all(rows[e]["not_applicable"] and not rows[e]["unobservable"] for e in needs_table)
    from metrostand.plugins.imu.diagnose import summary_line

    line = summary_line(d)
    assert line.endswith("; not applicable: earth_rate, lever_arm, time_offset")
    assert "unobservable: " + (", ".join(d["unobservable"]) or "none") + ";" in line
