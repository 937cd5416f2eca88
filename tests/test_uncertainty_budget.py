"""The uncertainty budget (docs/uncertainty.md): the budget command's document, sensitivity coefficients against
the estimator itself, doubling an input against the Monte Carlo, JCGM 101's tolerance and adaptive rule."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from metrostand import cli
from metrostand.hooks import UncertaintyModel, hookimpl
from metrostand.plugins.multifov.names import BUDGET_QUANTITIES
from metrostand.plugins.multifov import protocols
from metrostand.plugins.multifov.budget import MultiFovBudget
from metrostand.plugins.multifov.estimator import calibrate, fit
from metrostand.plugins.multifov.model import Observations
from metrostand.plugins.multifov.simulate import simulate_dataset
from metrostand.plugins.uncertainty import budget as B
from metrostand.plugins.uncertainty.inputs import from_entry

REPO = Path(__file__).resolve().parents[1]
PAPER_STAND = REPO / "procedures" / "stands" / "sim_paper_3fov.yaml"


def entry(id_: str, quantity: str, varies: str, hw_arcsec: float, axis: str | None = None) -> dict:
    e = {"id": id_, "quantity": quantity, "varies": varies, "distribution": "rectangular", "half_width": hw_arcsec,
         "unit": "arcsec", "source": "test"}
    if axis:
        e["axis"] = axis
    if varies == "harmonic":
        e["period_deg"] = 360
    return e


@pytest.fixture(scope="module")
def small():
    """A small paper-geometry calibration (3 FOVs, 9 × 9 points, 3 frames) and its budget problem."""
    nominal, truth = protocols.builtin("paper3")
    ds = simulate_dataset(nominal, truth, frames_per_point=3, seed=11, step_deg=1.0)
    res = calibrate(ds)
    return MultiFovBudget(res)


def test_budget_command_document(tmp_path):
    assert cli.main(["simulate", str(tmp_path / "ds"), "--frames", "3", "--step", "1.0"]) == 0
    out = tmp_path / "b.json"
    assert cli.main(["budget", str(tmp_path / "ds" / "dataset.yaml"), "--stand", str(PAPER_STAND), "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc["format"] == "metrostand-budget/1" and doc["monte_carlo"] is None
    assert len(doc["data"]["sha256"]) == 64 and doc["stand"]["name"] == "sim_paper_3fov"
    keys = [m["key"] for m in doc["measurands"]]
    for fid in (1, 2, 3):
        assert {f"f[{fid}]", f"x0[{fid}]", f"y0[{fid}]", f"q1[{fid}]"} <= set(keys)
    assert {f"{k}->1.{a}" for k in (2, 3) for a in ("yaw", "pitch", "roll")} <= set(keys)
    ids = [x["id"] for x in doc["inputs"]]
    assert "turntable.inner.accuracy" in ids and "star_simulator.collimation" in ids
    for m in doc["measurands"]:
        parts = [m["type_a"]["standard_uncertainty"]] + [c["contribution"] for c in m["type_b"] if not c["in_type_a"]]
        assert m["combined_standard_uncertainty"] == pytest.approx(math.sqrt(sum(p * p for p in parts)), rel=1e-12)
        assert m["expanded_uncertainty"] == pytest.approx(m["coverage_factor"] * m["combined_standard_uncertainty"])
        assert 1.959 < m["coverage_factor"] < 2.0  # ν_eff = n − k of the fit (hundreds): k just above 1.96
        assert [c["input"] for c in m["type_b"]] == ids
    assert {c["input"] for c in doc["measurands"][0]["type_b"] if c["in_type_a"]} == {
        "turntable.outer.resolution", "turntable.middle.resolution", "turntable.inner.resolution", "star_simulator.divergence"}
    # a constant beam direction is absorbed by the fitted star: (nearly) no contribution anywhere
    col = [c for m in doc["measurands"] for c in m["type_b"] if c["input"] == "star_simulator.collimation"]
    assert max(c["contribution"] for c in col) < 1e-3 * max(m["combined_standard_uncertainty"] for m in doc["measurands"])


RUN = REPO / "tests" / "engine_files" / "runs" / "paper3_small.mcap"


def _opened(monkeypatch) -> list[Path]:
    """The files the run log reader opens from now on, in order."""
    import metrostand.runlog as runlog

    opened, real = [], runlog.open_mcap

    def counting(path):
        opened.append(Path(path))
        return real(path)

    monkeypatch.setattr(runlog, "open_mcap", counting)
    return opened


def test_the_budget_of_a_run_log_reads_it_once(tmp_path, monkeypatch):
    """A recorded run log: the budget takes the run's header (its check, provenance and stand for the format) and the
    analysis its data from one read of the file (before, two: the analysis read it again; before that, four)."""
    opened = _opened(monkeypatch)
    out = tmp_path / "b.json"
    assert cli.main(["budget", str(RUN), "--stand", str(PAPER_STAND), "--json", str(out)]) == 0
    assert opened == [RUN]
    data = json.loads(out.read_text())["data"]
    assert (data["kind"], data["format"], data["devices"]["sensor"]["serial"]) == ("run_log", "multifov-dataset/1", "SIM-MFOV-1")
    assert data["run"]["stand_name"] == "sim_paper_3fov" and data["run"]["seed"] is not None


class _PathOnlyModel:
    """A third party's uncertainty model of the paper stand's turntable run logs whose ``load(path, warn)`` takes no
    reader (no ``takes_reader``): the star sensor's budget, reached through the path alone."""

    @staticmethod
    @hookimpl
    def metrostand_uncertainty_models():
        from metrostand.plugins.multifov.budget import load

        return [UncertaintyModel("runlog:turntable", lambda path, warn: load(path, warn), BUDGET_QUANTITIES)]


def test_a_model_whose_load_takes_no_reader_reads_the_run_log_itself(tmp_path, monkeypatch):
    """The same log budgeted by :class:`_PathOnlyModel`: its ``load`` gets the path and reads the log (a second read),
    to the same measurands as the star sensor's model that takes the reader."""
    import metrostand.registry as registry_mod

    reg = registry_mod.Registry(extra_plugins=[_PathOnlyModel])
    assert cli.main(["budget", str(RUN), "--stand", str(PAPER_STAND), "--json", str(tmp_path / "own.json")]) == 0
    monkeypatch.setattr(registry_mod, "default_registry", lambda: reg)
    opened = _opened(monkeypatch)
    assert cli.main(["budget", str(RUN), "--stand", str(PAPER_STAND), "--json", str(tmp_path / "path.json")]) == 0
    assert opened == [RUN, RUN]
    own, path_only = (json.loads((tmp_path / f).read_text()) for f in ("own.json", "path.json"))
    assert (own["data"]["format"], path_only["data"]["format"]) == ("multifov-dataset/1", "runlog:turntable")
    assert path_only["measurands"] == own["measurands"]


def test_the_budget_reads_a_data_set_descriptor_once_to_find_its_model(tmp_path, monkeypatch, capsys):
    """A descriptor of a format no plugin budgets: its ``format:`` line read once (before, again for the error)."""
    desc = tmp_path / "other.yaml"
    desc.write_text("format: other/1\n")
    reads, real = [], Path.read_text

    def counting(self, *args, **kwargs):
        reads.append(self)
        return real(self, *args, **kwargs)

    monkeypatch.setattr(Path, "read_text", counting)
    assert cli.main(["budget", str(desc), "--stand", str(PAPER_STAND), "--json", str(tmp_path / "b.json")]) == 2
    assert reads.count(desc) == 1
    assert capsys.readouterr().err.startswith(f"metrostand budget: {desc}: no installed plugin computes the budget of other/1 data")


@pytest.mark.parametrize("quantity,varies,axis", [("turntable_angle", "harmonic", "inner"), ("turntable_wobble", "harmonic", "outer"),
                                                  ("star_direction", "harmonic", "middle"), ("turntable_angle", "harmonic", "outer")])
def test_sensitivities_match_the_estimator(small, quantity, varies, axis):
    """c·u of each draw against a central difference through the estimator: the angles moved by ±u along the draw
    (u = 30 arcsec: the change is a good part of the measurands' σ, far above the solver's tolerance), stage 2
    refitted. The centroids are the estimate's own prediction (zero residuals): c is the Gauss–Newton
    coefficient (JᵀJ)⁻¹Jᵀ∂r/∂x, which leaves out the term of the residuals times ∂J/∂x (with the simulated
    noise left in, the refit differs from c·u by 1–4 % of the change along near-degenerate directions,
    docs/uncertainty.md). They agree to 0.5 % of each measurand's Type A σ plus 0.5 % of the change."""
    inp = from_entry(entry("x", quantity, varies, 30.0 * math.sqrt(3), axis))
    C = small.sensitivities(inp)
    ua, _ = small.type_a()
    o = small.obs
    uv0 = small.model.predict(small.p_hat, o)[0]
    q = small.draw_size(inp)[0]
    moved = 0.0
    for j in range(q):
        ys = []
        for sign in (1.0, -1.0):
            z = np.zeros(q)
            z[j] = sign * inp.u
            ang = o.angles_deg + np.rad2deg(small.perturbation({inp: z}))
            pert = Observations(o.fov, ang, o.t_s, uv0, o.sigma_px, o.point, o.test, o.t0_fov)
            ys.append(small.values(fit(small.model, pert, small.p_hat, small.free, step_sigma_tol=1e-7).p))
        change = (ys[0] - ys[1]) / 2  # the estimate's change for a draw of +u
        np.testing.assert_array_less(np.abs(change + C[:, j] * inp.u), 0.005 * ua + 0.005 * np.abs(change))  # minus: the estimator's angles moved, not the true ones
        moved = max(moved, float(np.max(np.abs(change) / ua)))
    assert moved > 0.1  # the draws move some measurand by a good part of its σ: the comparison has teeth


def test_doubling_an_input_moves_u_c_as_its_coefficient_predicts(small):
    """Doubling the outer axis' harmonic error: the linear u_c² grows by 3(c·u)², and the Monte Carlo through the
    estimator (only that input, plus the Type A noise) finds the predicted u_c within its sampling error."""
    base = from_entry(entry("turntable.outer.accuracy", "turntable_angle", "harmonic", 20.0, "outer"))
    twice = base.scaled(2.0)
    assert twice.u == pytest.approx(2 * base.u) and twice.half_width == pytest.approx(2 * base.half_width)
    lin1, lin2 = B.linear_budget(small, [base]), B.linear_budget(small, [twice])
    i = max(range(len(lin1)), key=lambda r: lin1[r]["type_b"][0]["contribution"] / lin1[r]["combined_standard_uncertainty"])
    r1, r2 = lin1[i], lin2[i]
    c = r1["type_b"][0]["sensitivity"]
    assert r2["type_b"][0]["sensitivity"] == pytest.approx(c)
    predicted = math.sqrt(r1["combined_standard_uncertainty"] ** 2 + 3 * (c * base.u) ** 2)
    assert r2["combined_standard_uncertainty"] == pytest.approx(predicted, rel=1e-12)
    assert predicted > 1.5 * r1["combined_standard_uncertainty"]  # the input dominates this measurand
    n = 400
    Y1 = B.run_trials(small, [base], n, seed=5, workers=1)
    Y2 = B.run_trials(small, [twice], n, seed=6, workers=1)
    s1, s2 = Y1[:, i].std(ddof=1), Y2[:, i].std(ddof=1)
    tol = 4.0 / math.sqrt(2 * (n - 1))  # 4 standard errors of a sample standard deviation
    assert s1 == pytest.approx(r1["combined_standard_uncertainty"], rel=tol)
    assert s2 == pytest.approx(predicted, rel=tol)


def test_numerical_tolerance_jcgm101():
    # JCGM 101 §7.9.2 example: u = 0.0245 written with two digits as 25 × 10⁻³: δ = 0.5 × 10⁻³
    assert B.numerical_tolerance(0.0245, 2) == pytest.approx(0.5e-3)
    assert B.numerical_tolerance(0.0245, 1) == pytest.approx(0.5e-2)
    assert B.numerical_tolerance(3.1, 2) == pytest.approx(0.05)


def test_coverage_factor_and_welch_satterthwaite():
    assert B.coverage_factor(math.inf) == pytest.approx(1.959964, abs=1e-6)
    assert B.coverage_factor(10) == pytest.approx(2.228139, abs=1e-6)
    # JCGM 100 G.4.1-like: two equal contributions with 5 and ∞ dof: ν_eff = (2u²)²/(u⁴/5) = 20
    assert B.welch_satterthwaite(np.array([1.0, 1.0]), np.array([5.0, math.inf])) == pytest.approx(20.0)


@pytest.fixture(scope="module")
def tiny():
    """3 FOVs × 5 × 5 points × 2 frames: Monte Carlo trials of a few ms."""
    nominal, truth = protocols.builtin("paper3")
    return MultiFovBudget(calibrate(simulate_dataset(nominal, truth, frames_per_point=2, seed=12, step_deg=2.0)))


class SumOfInputs:
    """A measurement model y = Σ xᵢ + e (e ~ N(0, 0.1²), ν = ∞) behind the BudgetProblem interface: the adaptive
    rule and JCGM 101 §8's comparison on a model whose exact answer is known."""

    quantities = ("x",)
    type_a_includes_per_point = False
    measurands = [B.Measurand("y", "1", 0.0)]

    def type_a(self):
        return np.array([0.1]), math.inf

    def sensitivities(self, inp):
        return np.ones((1, 1))

    def draw_size(self, inp):
        return (1,)

    def trial(self, draws, rng):
        return np.array([sum(float(z[0]) for z in draws.values()) + 0.1 * rng.standard_normal()])

    def describe(self):
        return {}


def normal(u: float) -> dict:
    return {"id": "n", "quantity": "x", "distribution": "normal", "standard_uncertainty": u, "unit": "1", "source": "test"}


def test_adaptive_monte_carlo_stops_when_stable_and_agrees_for_a_normal_model():
    problem, inputs = SumOfInputs(), [from_entry(normal(0.3))]
    linear = B.linear_budget(problem, inputs)
    assert linear[0]["combined_standard_uncertainty"] == pytest.approx(math.sqrt(0.1 ** 2 + 0.3 ** 2))
    mc = B.adaptive_monte_carlo(problem, inputs, n_dig=2, batch=10_000, seed=1, workers=1)
    assert mc["converged"] and mc["batches"] >= 2 and mc["trials"] == 10_000 * mc["batches"]
    r = mc["measurands"]["y"]
    assert r["numerical_tolerance"] == pytest.approx(0.5e-2)  # u ≈ 0.32 = 32 × 10⁻²
    assert abs(r["standard_uncertainty"] - linear[0]["combined_standard_uncertainty"]) < r["numerical_tolerance"]
    assert B.compare(linear, mc)[0]["agree"]


def test_monte_carlo_reports_where_the_linear_interval_does_not_hold():
    """A dominant rectangular input: the 95 % interval is ±0.95·a = ±1.65 u, not the linear ±1.96 u (JCGM 101 §9.2's
    lesson): the comparison says so, although both u agree."""
    problem = SumOfInputs()
    inputs = [from_entry({"id": "r", "quantity": "x", "distribution": "rectangular", "half_width": 3.0, "unit": "1",
                          "source": "test"})]
    linear = B.linear_budget(problem, inputs)
    mc = B.adaptive_monte_carlo(problem, inputs, n_dig=2, batch=10_000, seed=2, workers=1)
    c = B.compare(linear, mc)[0]
    assert mc["converged"] and c["u_agree"] and not c["interval_agree"] and not c["agree"]
    assert mc["measurands"]["y"]["interval"][1] == pytest.approx(0.95 * 3.0, rel=0.02)


def test_adaptive_monte_carlo_says_when_it_is_not_stable():
    mc = B.adaptive_monte_carlo(SumOfInputs(), [from_entry(normal(0.3))], n_dig=3, batch=100, max_trials=200, seed=4, workers=1)
    assert not mc["converged"] and mc["trials"] == 200 and mc["batches"] == 2


def test_per_point_inputs_are_part_of_type_a(tiny):
    """A per-point input is listed with its contribution but, with Type A from the residual scatter, not added."""
    pp = from_entry(entry("turntable.outer.resolution", "turntable_angle", "per_point", 5.0, "outer"))
    run = from_entry(entry("turntable.outer.accuracy", "turntable_angle", "per_run", 5.0, "outer"))
    for m in B.linear_budget(tiny, [pp, run]):
        a, (c_pp, c_run) = m["type_a"]["standard_uncertainty"], m["type_b"]
        assert c_pp["in_type_a"] and not c_run["in_type_a"] and c_pp["contribution"] > 0
        assert m["combined_standard_uncertainty"] == pytest.approx(math.hypot(a, c_run["contribution"]), rel=1e-12)


def test_coverage_check_in_simulation():
    """The coverage check's machinery on 30 trials (the benchmark runs 1000, docs/uncertainty.md): with the stand's
    Type B errors applied to the true angles, ±U covers about 95 % of the errors, ±t·u_A visibly less."""
    from metrostand.plugins.multifov import coverage
    from metrostand.plugins.multifov.names import BUDGET_QUANTITIES
    from metrostand.plugins.uncertainty.inputs import stand_inputs
    from metrostand.registry import default_registry
    from metrostand.stand import load_stand

    inputs = [x for x in stand_inputs(load_stand(PAPER_STAND, default_registry()), BUDGET_QUANTITIES)
              if x.id != "star_simulator.divergence"]
    nominal, truth = protocols.builtin("paper3")
    r = coverage.run(nominal, truth, inputs, 30, seed=3, sigma_px=0.001, workers=2, frames_per_point=3, step_deg=1.0)
    assert 0.88 <= r["covered_full"] <= 0.99
    assert r["covered_type_a"] < r["covered_full"] - 0.05
    assert min(v["type_a"] for v in r["per_measurand"].values()) < 0.7  # f: dominated by the turntable's harmonic


def test_simulated_errors_reach_the_centroids():
    from metrostand.plugins.multifov.coverage import simulate_with_errors

    nominal, truth = protocols.builtin("paper3")
    big = from_entry(entry("turntable.middle.accuracy", "turntable_angle", "per_run", 36.0, "middle"))
    clean = simulate_with_errors(nominal, truth, [], 5, 0.0, frames_per_point=1, step_deg=2.0)
    moved = simulate_with_errors(nominal, truth, [big], 5, 0.0, frames_per_point=1, step_deg=2.0)
    np.testing.assert_array_equal(clean.frames.angles_deg, moved.frames.angles_deg)  # the reported angles
    shift = np.abs(moved.frames.uv_px - clean.frames.uv_px).max()
    assert 0.05 < shift < 5.0  # up to 36 arcsec ≈ 2 px at 17.6 arcsec per px


def test_the_budget_format_is_stated_once_in_its_schema():
    """The budget's writer (uncertainty) and its readers (certificate, archive) take ``metrostand-budget/1`` from
    schemas/metrostand-budget-1.schema.json; no plugin restates it."""
    from metrostand.plugins.archive.ingest import BUDGET_FORMAT
    from metrostand.plugins.uncertainty.names import FORMAT

    root = Path(__file__).resolve().parents[1]
    schema = json.loads((root / "schemas" / "metrostand-budget-1.schema.json").read_text())
    assert FORMAT == BUDGET_FORMAT == schema["properties"]["format"]["const"] == "metrostand-budget/1"
    restated = [str(p.relative_to(root)) for p in sorted((root / "plugins").rglob("*.py"))
                if '"metrostand-budget/1"' in p.read_text(encoding="utf-8")]
    assert restated == []
