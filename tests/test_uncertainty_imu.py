"""The IMU side of the budget (docs/uncertainty.md): local g and the table's rate accuracy reach the 24 parameters of
imu-calibration/1 through the same budget command as the star sensor's."""
from __future__ import annotations

import json
import math
import shutil

import numpy as np
import pytest

from metrostand import cli
from metrostand.errors import UserError
from metrostand.plugins.imu.budget import load, scaled_rows
from metrostand.plugins.imu.calibrate import fit
from metrostand.plugins.uncertainty.inputs import from_entry

STAND = """name: imu_rate_table
devices:
  turntable: {kind: turntable, plugin: sim}
uncertainty:
  inputs:
    - {id: site.gravity, quantity: gravity, distribution: normal, standard_uncertainty: 200, unit: mGal,
       source: "local g from the normal gravity formula at the site's latitude and height (no gravity survey)"}
    - {id: table.rate_accuracy, quantity: rate_scale, distribution: rectangular, half_width: 10, unit: ppm,
       source: "rate table datasheet: rate accuracy ±0.001 %", certificate: RT-2026-001}
"""


@pytest.fixture(scope="module")
def imu(tmp_path_factory):
    d = tmp_path_factory.mktemp("imu")
    assert cli.main(["imu", "simulate", str(d / "ds"), "--rate-hz", "50", "--static-s", "2", "--rate-s", "2"]) == 0
    (d / "stand.yaml").write_text(STAND)
    return d


def test_imu_budget_command(imu):
    out = imu / "b.json"
    assert cli.main(["budget", str(imu / "ds" / "dataset.yaml"), "--stand", str(imu / "stand.yaml"), "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc["data"]["format"] == "imu-dataset/1" and len(doc["measurands"]) == 24
    m = {x["key"]: x for x in doc["measurands"]}
    g = 9.80665  # the simulated site's g (imu.md)
    for a in "xyz":
        s, s_g = m[f"acc.s_{a}"], m[f"gyr.s_{a}"]
        grav, rate = s["type_b"][:2]  # the stand's two; then the table's assumed defaults (it declares none)
        # y = s·u: a true g larger by δ makes the fitted scale larger by s·δ/g; a rate scale error ε, the gyro's by s·ε
        assert grav["sensitivity"] == pytest.approx(s["value"] / g, rel=1e-6)
        assert s_g["type_b"][1]["sensitivity"] == pytest.approx(s_g["value"], rel=1e-6)
        assert abs(rate["sensitivity"]) < 1e-9 and abs(s_g["type_b"][0]["sensitivity"]) < 1e-9
        assert s["combined_standard_uncertainty"] == pytest.approx(  # the table's arcsec add < 1e-5 relative here
            math.hypot(s["type_a"]["standard_uncertainty"], s["value"] / g * 2e-3), rel=1e-5)
    for key in ("acc.b_x", "acc.n_xy", "gyr.b_z"):  # biases and misalignments do not see either input
        assert all(c["contribution"] < 1e-6 * m[key]["combined_standard_uncertainty"] for c in m[key]["type_b"][:2])


def test_a_data_set_that_names_no_format_is_refused_not_budgeted_as_a_star_sensor(imu, capsys):
    """An IMU data set whose descriptor lost its ``format:`` line: refused at the descriptor, naming the data set formats
    the plugins budget (before, it went to the star sensor's model, which refused the stand's IMU inputs instead)."""
    desc = imu / "nofmt" / "dataset.yaml"
    shutil.copytree(imu / "ds", desc.parent)
    text = (imu / "ds" / "dataset.yaml").read_text()
    desc.write_text(text.replace("format: imu-dataset/1\n", "", 1))
    assert "format:" not in desc.read_text()
    code = cli.main(["budget", str(desc.parent), "--stand", str(imu / "stand.yaml"), "--json", str(imu / "n.json")])
    assert (code, capsys.readouterr().err) == (2, f"metrostand budget: {desc}:1:1: format: the data set names no format "
                                                  "(known: imu-dataset/1, multifov-dataset/1) — add the line 'format: FORMAT', "
                                                  "FORMAT its data's format (one of the known)\n")
    assert not (imu / "n.json").exists()


def test_imu_sensitivity_matches_the_estimator(imu):
    """Refits with g off by ±0.05 m/s² (and the rate scale by ±50 ppm) move the scales as c predicts."""
    pb = load(str(imu / "ds" / "dataset.yaml"))
    res = pb.res
    for quantity, x, unit in (("gravity", 0.05, "m/s^2"), ("rate_scale", 50.0, "ppm")):
        inp = from_entry({"id": "x", "quantity": quantity, "distribution": "normal", "standard_uncertainty": x,
                          "unit": unit, "source": "test"})
        c = pb.sensitivities(inp)[:, 0]
        # the data were made with the true rows; the estimator assumes rows off by −x: refit with those (central
        # difference over ±x: the scale goes with 1/(1 − x/g), whose second-order term would show at 0.5 %)
        est = [fit(res.model, scaled_rows(res.rows, pb.g, quantity, sign * inp.u), res.y, res.sigma_sample, res.p, res.free,
                   known_sigma=res.known_sigma).p[pb.idx] for sign in (-1.0, 1.0)]
        change = (est[0] - est[1]) / 2
        np.testing.assert_allclose(change, c * inp.u, rtol=2e-3, atol=1e-3 * np.abs(c * inp.u).max())


def test_imu_run_log_budget(imu, tmp_path):
    """``metrostand budget RUN.mcap`` of an IMU run (imu_multiposition on sim_imu) takes the IMU's budget through
    the run log's format (runlog:imu): the values ``metrostand calibrate RUN.mcap`` fits, the parameters static
    positions cannot determine (gyro scales and misalignments) held and no measurand, local g reaching the
    accelerometer scales."""
    from pathlib import Path

    from metrostand.plugins.uncertainty.certificate import check_budget

    root = Path(__file__).resolve().parents[1]
    run = tmp_path / "imu.mcap"
    assert cli.main(["run", str(root / "procedures" / "imu_multiposition.yaml"), "--stand",
                     str(root / "procedures" / "stands" / "sim_imu.yaml"), "--out", str(run), "--seed", "3",
                     "--no-progress"]) == 0
    assert cli.main(["calibrate", str(run), "--json", str(tmp_path / "cal.json")]) == 0
    stand = tmp_path / "sim_imu.yaml"  # the run's stand (budget refuses another by name) with the inputs of STAND
    stand.write_text((root / "procedures" / "stands" / "sim_imu.yaml").read_text() + STAND[STAND.index("uncertainty:"):])
    assert cli.main(["budget", str(run), "--stand", str(stand), "--json", str(tmp_path / "b.json")]) == 0
    doc, cal = (json.loads((tmp_path / f).read_text()) for f in ("b.json", "cal.json"))
    check_budget(doc)
    held = [f"gyr.s_{a}" for a in "xyz"] + [f"gyr.n_{p}" for p in ("xy", "xz", "yx", "yz", "zx", "zy")]
    assert doc["data"]["format"] == "runlog:imu" and doc["analysis"]["held"] == held
    m = {x["key"]: x for x in doc["measurands"]}
    assert sorted(m) == sorted(k for k in cal["parameters"] if k not in held) and len(m) == 15
    for key, x in m.items():
        assert x["value"] == pytest.approx(cal["parameters"][key]["value"], rel=1e-9, abs=1e-15)
    g = 9.80665  # sim_imu's site
    for a in "xyz":
        s = m[f"acc.s_{a}"]
        assert s["type_b"][0]["sensitivity"] == pytest.approx(s["value"] / g, rel=1e-6)
        assert s["combined_standard_uncertainty"] == pytest.approx(
            math.hypot(s["type_a"]["standard_uncertainty"], s["value"] / g * 2e-3), rel=1e-9)
    cut = tmp_path / "cut.mcap"  # a run killed after its first positions: too few to calibrate
    cut.write_bytes(run.read_bytes()[: run.stat().st_size // 10])
    with pytest.raises(UserError, match="the data cannot determine acc.s_") as info:
        cli.main(["budget", str(cut), "--stand", str(stand), "--json", str(tmp_path / "c.json"), "--debug"])
    assert info.value.file == cut and "a budget needs a calibration" in str(info.value)


# -- the coverage factor of each triad (QA finding 5) ------------------------------------------------------------------
from shared_data import shared_data  # noqa: E402

FERRARIS = shared_data() / "imu"
needs_ferraris = pytest.mark.skipif(not (FERRARIS / "example_ferraris_session.csv").is_file(),
                                    reason=f"the real IMU session is not in {FERRARIS}")


@pytest.fixture(scope="module")
def ferraris(tmp_path_factory):
    """The Ferraris session imported as docs/imu.md does it, and a stand declaring only local g."""
    d = tmp_path_factory.mktemp("ferraris")
    assert cli.main(["imu", "import", str(FERRARIS / "example_ferraris_session.csv"), "--sections",
                     str(FERRARIS / "example_ferraris_session_list.json"), "--sample-rate-hz", "102.4",
                     "--out", str(d / "ds")]) == 0
    (d / "stand.yaml").write_text(STAND.split("    - {id: table.rate_accuracy")[0])
    return d


def _t975(dof):
    from scipy import stats

    return float(stats.t.ppf(0.975, dof))


@needs_ferraris
def test_ferraris_coverage_factor_is_that_of_the_triads_own_dof(ferraris):
    """The acc σ is widened by the acc triad's χ²/dof on 6 dof, so its k is t₀.₉₇₅(6) = 2.45, not t of both triads'
    pooled 21 dof (2.08, QA finding 5: U(acc.b_x) 0.0194 instead of ≈ 0.0228); the gyro's is t₀.₉₇₅(15)."""
    out = ferraris / "b.json"
    # suspect (acc χ²/dof 1430: the hand-held faces), budgeted on request
    assert cli.main(["budget", str(ferraris / "ds"), "--stand", str(ferraris / "stand.yaml"), "--json", str(out), "--accept-suspect"]) == 0
    doc = json.loads(out.read_text())
    m = {x["key"]: x for x in doc["measurands"]}
    cal = load(str(ferraris / "ds")).res
    assert list(cal.dof) == [6, 15] and np.all(cal.chi2 > cal.dof)  # both triads' σ widened by their own χ²/dof
    assert doc["analysis"]["type_a_dof"] == {"acc": 6.0, "gyr": 15.0}
    for key, dof in (("acc.b_x", 6), ("acc.n_xy", 6), ("gyr.b_x", 15), ("gyr.n_xy", 15)):
        x = m[key]  # no Type B contribution: ν_eff is the triad's dof
        assert x["type_a"]["dof"] == dof
        assert x["coverage_factor"] == pytest.approx(_t975(dof), rel=1e-9)
    assert m["acc.b_x"]["coverage_factor"] == pytest.approx(2.447, abs=1e-3)
    assert m["acc.b_x"]["expanded_uncertainty"] == pytest.approx(_t975(6) * m["acc.b_x"]["type_a"]["standard_uncertainty"])
    s = m["acc.s_x"]  # with g: Welch–Satterthwaite of the 6-dof Type A and the infinite-dof gravity input
    ua, ub = s["type_a"]["standard_uncertainty"], s["type_b"][0]["contribution"]
    nu = (ua**2 + ub**2) ** 2 / (ua**4 / 6)
    assert s["effective_dof"] == pytest.approx(nu, rel=1e-9) and s["coverage_factor"] == pytest.approx(_t975(nu), rel=1e-9)


def test_simulated_coverage_factor_per_triad(tmp_path):
    """A simulated 24-position set whose accelerometers miss a non-linearity (acc χ²/dof ≫ 1, σ from the statics'
    scatter): the acc measurands' k is t₀.₉₇₅ of the acc triad's dof, the gyro's that of the σ it uses (its own
    dof when its χ²/dof widens it, else the static scatter's), never of the pooled dof."""
    from metrostand.plugins.imu.budget import ImuBudget, sigma_dof
    from metrostand.plugins.imu.calibrate import fit_dataset
    from metrostand.plugins.imu.runlog import held
    from metrostand.plugins.imu.simulate import design, simulate, true_parameters
    from metrostand.plugins.uncertainty.budget import linear_budget

    ds = simulate(design("positions24", static_s=1.0), true_parameters(np.random.default_rng(5)), fs=100.0, seed=5,
                  effects=[{"id": "scale_factor_nonlinearity", "acc.k2_x": 1e-3}])
    ds.noise = None  # σ from the statics' scatter
    res = fit_dataset(ds, fixed=held(ds))
    pb = ImuBudget(ds, res)
    static = (ds.kind == "static") & (ds.role == "cal")
    scatter = 3 * (static.sum() - len(np.unique(ds.segment[static])))
    assert res.chi2[0] / res.dof[0] > 100 and res.dof[0] == 60
    expected = [res.dof[0], res.dof[1] if res.chi2[1] > res.dof[1] else scatter]
    np.testing.assert_array_equal(sigma_dof(ds, res), expected)
    inp = from_entry({"id": "g", "quantity": "gravity", "distribution": "normal", "standard_uncertainty": 1e-9,
                      "unit": "m/s^2", "source": "test"})
    for row in linear_budget(pb, [inp]):
        dof = expected[0 if row["key"].startswith("acc.") else 1]
        assert row["type_a"]["dof"] == dof and dof != res.dof_total
        assert row["coverage_factor"] == pytest.approx(_t975(dof), rel=1e-6), row["key"]


# -- the turntable's Type B inputs and a hand-held session's turns (QA finding 4) ---------------------------------------
TABLE_STAND = STAND + """    - {id: turntable.outer.accuracy, quantity: turntable_angle, axis: outer, varies: per_point, distribution: rectangular,
       half_width: 2, unit: arcsec, source: "table certificate: positioning accuracy ±2 arcsec", certificate: TT-2026-01}
    - {id: turntable.middle.accuracy, quantity: turntable_angle, axis: middle, varies: harmonic, period_deg: 360,
       distribution: rectangular, half_width: 2, unit: arcsec, source: "table certificate"}
    - {id: turntable.inner.accuracy, quantity: turntable_angle, axis: inner, distribution: normal, standard_uncertainty: 1,
       unit: arcsec, source: "table certificate"}
    - {id: turntable.outer.wobble, quantity: turntable_wobble, axis: outer, distribution: rectangular, half_width: 3,
       unit: arcsec, source: "table certificate: axis orthogonality ±3 arcsec"}
    - {id: turntable.middle.wobble, quantity: turntable_wobble, axis: middle, distribution: rectangular, half_width: 3,
       unit: arcsec, source: "table certificate"}
    - {id: turntable.inner.wobble, quantity: turntable_wobble, axis: inner, varies: per_point, distribution: rectangular,
       half_width: 1, unit: arcsec, source: "table certificate: wobble ±1 arcsec"}
    - {id: turntable.levelling, quantity: turntable_levelling, distribution: rectangular, half_width: 5, unit: arcsec,
       source: "levelled with a precision level, 5 arcsec"}
"""


def _input(quantity, x, unit="arcsec", **extra):
    return from_entry({"id": "x", "quantity": quantity, "distribution": "normal", "standard_uncertainty": x,
                       "unit": unit, "source": "test", **extra})


@pytest.mark.parametrize("quantity, extra", [
    ("turntable_angle", {"axis": "outer"}), ("turntable_angle", {"axis": "middle", "varies": "harmonic", "period_deg": 360}),
    ("turntable_wobble", {"axis": "middle"}), ("turntable_levelling", {}),
    ("turntable_angle", {"axis": "inner", "varies": "per_point"})], ids=lambda v: str(v))
def test_table_input_sensitivity_matches_refits_of_the_perturbed_attitudes(imu, quantity, extra):
    """c of each table input against refits with the commanded attitudes moved by ±u (the data made with the true
    attitudes, the estimator given the perturbed ones): the change of every measurand within 1 % of c·u."""
    from metrostand.plugins.imu import table_inputs as T
    from metrostand.plugins.imu.calibrate import fit_dataset

    pb = load(str(imu / "ds" / "dataset.yaml"))
    inp = _input(quantity, 20.0, **extra)
    C = pb.sensitivities(inp)
    assert np.abs(C).max() > 0
    columns = range(C.shape[1]) if inp.varies != "per_point" else [0, 5]  # per segment: two of them
    for j in columns:
        if inp.varies == "per_point":
            seg = pb.segments_of[inp][j]
            pert = lambda s: _one_segment(pb.ds, T.perturbed(pb.ds, inp, 0, s * inp.u), seg)  # noqa: E731
        else:
            pert = lambda s: T.perturbed(pb.ds, inp, j, s * inp.u)  # noqa: E731
        est = [fit_dataset(pert(s)).p[pb.idx] for s in (-1.0, 1.0)]
        change = (est[0] - est[1]) / 2  # the estimator's attitudes off by −u: the estimate moves by +c·u
        np.testing.assert_allclose(change, C[:, j] * inp.u, rtol=1e-2, atol=1e-2 * np.abs(C[:, j] * inp.u).max())


def _one_segment(ds, moved, label):
    """``ds`` with the table state of segment ``label`` taken from ``moved`` (a per-segment input's one draw)."""
    from metrostand.plugins.imu.table_inputs import moved as with_state

    sel = ds.segment == label
    return with_state(ds, angles_deg=np.where(sel[:, None], moved.angles_deg, ds.angles_deg))


def test_table_inputs_reach_misalignments_and_biases(imu, tmp_path):
    """With the table's angle accuracy, wobble and levelling declared, the misalignments get Type B contributions (they
    were Type A only: QA finding 4) and the declared inputs are used as declared, no defaults added."""
    (tmp_path / "stand.yaml").write_text(TABLE_STAND)
    out = tmp_path / "b.json"
    assert cli.main(["validate", str(tmp_path / "stand.yaml")]) == 0
    assert cli.main(["budget", str(imu / "ds" / "dataset.yaml"), "--stand", str(tmp_path / "stand.yaml"), "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert [x["id"] for x in doc["inputs"]][2:] == ["turntable.outer.accuracy", "turntable.middle.accuracy",
                                                   "turntable.inner.accuracy", "turntable.outer.wobble",
                                                   "turntable.middle.wobble", "turntable.inner.wobble", "turntable.levelling"]
    assert doc["analysis"]["notes"] == []
    m = {x["key"]: x for x in doc["measurands"]}
    for key in ("acc.n_xy", "acc.n_zx", "gyr.n_xy", "acc.b_x"):
        table = [c for c in m[key]["type_b"] if c["input"].startswith("turntable.")]
        assert max(c["contribution"] for c in table) > 0.05 * m[key]["type_a"]["standard_uncertainty"], key
    for c in m["acc.s_x"]["type_b"]:  # gravity along an axis to first order: the table's angles do not move the scales
        if c["input"].startswith("turntable."):
            assert c["contribution"] < 1e-3 * m["acc.s_x"]["combined_standard_uncertainty"]


def test_a_stand_without_table_inputs_gets_noted_defaults(imu):
    out = imu / "d.json"
    assert cli.main(["budget", str(imu / "ds" / "dataset.yaml"), "--stand", str(imu / "stand.yaml"), "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    ids = [x["id"] for x in doc["inputs"]]
    assert ids == ["site.gravity", "table.rate_accuracy"] + [f"turntable.{a}.accuracy" for a in ("outer", "middle", "inner")] + [
        f"turntable.{a}.wobble" for a in ("outer", "middle", "inner")] + ["turntable.levelling"]
    assert all(x["source"].startswith("assumed default") for x in doc["inputs"][2:])
    assert len(doc["analysis"]["notes"]) == 7 and all("assumed default" in n for n in doc["analysis"]["notes"])


@needs_ferraris
def test_hand_held_turn_angles(ferraris, tmp_path):
    """The Ferraris session has no table: its turns' angles are an input (turn_angle), or the budget says they are
    taken as exact. One turn of 2π rad off by x moves its axis' gyro scale by s·x/2π (no redundancy: QA finding 4)."""
    out = ferraris / "b.json"
    assert cli.main(["budget", str(ferraris / "ds"), "--stand", str(ferraris / "stand.yaml"), "--json", str(out),
                     "--accept-suspect"]) == 0
    assert json.loads(out.read_text())["analysis"]["notes"] == [
        "the turn angles of the hand-held turns are taken as exact: the stand declares no turn_angle input"]
    stand = tmp_path / "hand.yaml"
    stand.write_text((ferraris / "stand.yaml").read_text() + """    - {id: session.turn_angle, quantity: turn_angle, varies: per_point,
       distribution: rectangular, half_width: 2, unit: deg, source: "hand-held turn against a mark, ±2°"}
""")
    assert cli.main(["budget", str(ferraris / "ds"), "--stand", str(stand), "--json", str(tmp_path / "t.json"),
                     "--accept-suspect"]) == 0
    doc = json.loads((tmp_path / "t.json").read_text())
    assert doc["analysis"]["notes"] == []
    m = {x["key"]: x for x in doc["measurands"]}
    for a in "xyz":
        s = m[f"gyr.s_{a}"]
        turn = next(c for c in s["type_b"] if c["input"] == "session.turn_angle")
        assert turn["draws"] == 3 and turn["sensitivity"] == pytest.approx(s["value"] / (2 * np.pi), rel=1e-3)
        assert s["combined_standard_uncertainty"] > 10 * s["type_a"]["standard_uncertainty"]
    assert all(c["contribution"] == 0 for c in m["acc.s_x"]["type_b"] if c["input"] == "session.turn_angle")


def test_inputs_that_cannot_act_on_the_data_are_refused(imu, tmp_path, capsys):
    stand = tmp_path / "s.yaml"
    stand.write_text(STAND + """    - {id: hand.turn, quantity: turn_angle, distribution: normal, standard_uncertainty: 1, unit: deg,
       source: "x"}
""")
    capsys.readouterr()
    assert cli.main(["budget", str(imu / "ds" / "dataset.yaml"), "--stand", str(stand), "--json", str(tmp_path / "x.json")]) == 2
    err = capsys.readouterr().err
    line = len(STAND.splitlines()) + 1  # the input's line
    assert f"{stand}:{line}:7: input hand.turn: turn_angle is the known angle of a hand-held turn" in err and " — " in err
