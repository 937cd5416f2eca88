"""``metrostand design`` (issue 14): the lab-time model is the dry run's, the Fisher information is the estimator's
Cramér–Rao bound, a designed track meets its targets in less time than the paper's protocol with every effect
detectable and the bound below it, and its Monte Carlo gives the same numbers on a dask cluster as on the
process pool. The full-size search and the 200-trial Monte Carlo are in benchmarks/bench_design.py."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from metrostand.plugins.design import information as inf
from metrostand.plugins.design import labtime, verify
from metrostand.plugins.design.commands import design, stand_setup
from metrostand.plugins.design.procedure import procedure_yaml
from metrostand.plugins.design.sweeps import SweepCandidate, sweep_layout, swept_frames, track_of
from metrostand.plugins.design.tracks import PAPER, Candidate, layout, timed_track

REPO = Path(__file__).resolve().parents[1]
STAND = REPO / "procedures" / "stands" / "sim_paper_3fov.yaml"
PAPER_PROC = REPO / "procedures" / "multi_fov_calibration.yaml"
SMALL_GRID = {"half_width_deg": (4.75,), "side": (5,), "inner_stations": (1, 4), "order": ("zigzag", "shuffled")}
SMALL_POOL = Candidate(half_width_deg=5.0, side=9, inner_stations=4)
SMALL_SWEEPS = {"axis": ("middle",), "half_width_deg": (4.25,), "lines": (4,), "inner_stations": (2, 4), "passes": (1, 2)}


@pytest.fixture(scope="module")
def setup():
    return stand_setup(STAND)


@pytest.fixture(scope="module")
def doc():
    from metrostand.plugins.design.effects_check import hidden_scales

    return design(STAND, grid=SMALL_GRID, sweep_grid=SMALL_SWEEPS, pool=SMALL_POOL, rounds=6, workers=1,
                  effect_scale=list(hidden_scales().items()))


def test_lab_time_of_the_papers_protocol_is_the_dry_runs(setup) -> None:
    _, seconds = timed_track(layout(setup.nominal, PAPER), PAPER, setup.timing)
    dry = labtime.plan_seconds(PAPER_PROC, STAND)
    print(f"paper's protocol: {seconds:.1f} s = {seconds / 3600:.2f} h on the stand (dry run {dry:.1f} s)")
    assert seconds == pytest.approx(dry, rel=1e-12)


def test_designed_track_meets_its_targets_in_less_time_with_every_effect_detectable(doc, setup, tmp_path) -> None:
    d = doc["design"]
    assert all(d["sigma"][q] <= t * (1 + 1e-9) for q, t in doc["targets"].items())
    assert min(d["significance"].values()) >= 5.0
    assert set(d["significance"]) | set(doc["not_revealable"]) == {inf.effect_label(e) for e in inf.catalogue_effects(
        __import__("metrostand.plugins.diagnosis.diagnose", fromlist=["x"]).registry_effects())}
    assert "axis_nonorthogonality" in d["significance"] and doc["paper"]["significance"]["axis_nonorthogonality"] < 5.0
    assert d["lab_time_s"] < doc["paper"]["lab_time_s"]
    b = doc["bound"]
    assert b["frames_lower"] <= b["frames_design"] * (1 + 1e-9)
    assert b["seconds_lower"] <= d["lab_time_s"]
    # the written procedure runs through the dry run in exactly the design's lab time
    # the search picked the faster family, and says by how much
    fam = doc["families"]
    assert fam["stop_and_stare"] is not None and fam["sweep"] is not None
    times = {k: fam[k]["lab_time_s"] for k in ("stop_and_stare", "sweep")}
    assert fam["winner"] == d["family"] == min(times, key=times.get)
    assert fam["other_over_winner"] == pytest.approx(max(times.values()) / min(times.values()), rel=1e-12)
    assert d["lab_time_s"] == min(times.values())
    sb = doc["sweep_bound"]  # the relaxation over whole lines: certified below its own best continuous design
    assert 0 < sb["frames_lower"] <= sb["frames_design"] * (1 + 1e-9) and sb["support"] <= sb["lines"]
    cand = doc["track"]
    if d["family"] == "stop_and_stare":  # the written procedure runs through the dry run in exactly the design's lab time
        path = tmp_path / "track.yaml"
        path.write_text(procedure_yaml(doc["layout"], cand, "designed", "a test design"))
        assert labtime.plan_seconds(path, STAND) == pytest.approx(d["lab_time_s"], rel=1e-12)


def test_sweeps_win_when_every_stop_costs_a_long_settle(setup, tmp_path) -> None:
    """With a 5 s settle after each move (a table that rings long), the swept raster wins; the design is written with
    ``sweep`` steps whose dry run is its lab time, and its Monte Carlo simulates the sweep frame by frame."""
    d = design(STAND, grid=SMALL_GRID, sweep_grid=SMALL_SWEEPS, pool=SMALL_POOL, rounds=6, workers=1, settle_s=5.0)
    fam = d["families"]
    assert d["design"]["family"] == fam["winner"] == "sweep"
    assert fam["stop_and_stare"]["lab_time_s"] == pytest.approx(fam["other_over_winner"] * d["design"]["lab_time_s"], rel=1e-12)
    assert all(d["design"]["sigma"][q] <= t * (1 + 1e-9) for q, t in d["targets"].items())
    assert min(d["design"]["significance"].values()) >= 5.0
    path = tmp_path / "track.yaml"
    text = procedure_yaml(d["layout"], d["track"], "designed", "a test design")
    assert "  - sweep: {axis: " in text and "  - track:" not in text
    path.write_text(text)
    assert labtime.plan_seconds(path, STAND) == pytest.approx(d["design"]["lab_time_s"], rel=1e-9)
    track, seconds = track_of(d["layout"], d["track"], setup.timing)
    assert seconds == d["design"]["lab_time_s"] and len(track.fov) == d["design"]["points"]
    (err,) = verify.run(setup.nominal, setup.truth, track, setup.sigma_px, 1, 3, workers=1)
    assert all(abs(e) < 5 * s for e, s in err.values())  # one swept trial: errors within 5σ of its own CRB


def _rate_segments(lay, cand, timing) -> str:
    """A procedure of core steps timed as the design's sweeps: per line a ``move`` to its backed-off start and a
    ``rate`` segment of |B − A|/|R| s capturing the line's frames."""
    from metrostand.plugins.design.sweeps import lines_of

    out = ["name: sweeps_as_rate_segments", "steps:", "  - light: {on: true, level: 1.0}"]
    for fid, starts, axis, ends in zip(lay.fovs, lay.starts, lay.axis, lay.ends):
        out.append(f"  - select_fov: {{fov: {fid}}}")
        rate = np.full(len(starts), cand.rate_deg_s)
        back, _ = timing.sweep_ends(starts, axis, ends, rate)
        frames = [ln.frames for ln in lines_of(starts, axis, ends, cand.rate_deg_s, timing.frame_period_s)]
        for b, a, j, e, n in zip(back, starts, axis, ends, frames):
            name = labtime.AXES[j]
            out.append("  - move: {" + ", ".join(f"{k}: {float(v)!r}" for k, v in zip(labtime.AXES, b)) + "}")
            out.append(f"  - rate: {{axes: {{{name}: {float(np.sign(e - a[j]) * cand.rate_deg_s)!r}}}, "
                       f"duration_s: {float(abs(e - a[j]) / cand.rate_deg_s)!r}, capture: {{frames: {int(n)}}}}}")
    return "\n".join(out) + "\n"


@pytest.mark.parametrize("cand", [SweepCandidate("outer", 4.75, 3, 2, 2, 0.37), SweepCandidate("middle", 4.5, 5, 3, 1, 0.05)],
                         ids=["outer-2-passes", "middle-1-pass"])
def test_lab_time_of_sweeps_is_the_plans_rate_segments(cand, setup, tmp_path) -> None:
    lay = sweep_layout(setup.nominal, cand)
    seconds = swept_frames(lay, cand, setup.timing).seconds
    path = tmp_path / "sweeps.yaml"
    path.write_text(_rate_segments(lay, cand, setup.timing))
    dry = labtime.plan_seconds(path, STAND)
    print(f"{lay.lines()} lines at {cand.rate_deg_s} deg/s: {seconds:.3f} s (dry run of the rate segments {dry:.3f} s)")
    assert seconds == pytest.approx(dry, rel=1e-9)


def test_lab_time_of_a_written_sweep_procedure_is_the_dry_runs(setup, tmp_path) -> None:
    from metrostand.registry import default_registry

    try:
        default_registry().step_type("sweep")
    except LookupError:
        pytest.skip("no sweep step type installed (the multifov plugin's sweep step, issue 14 item 2)")
    cand = SweepCandidate("middle", 4.75, 4, 2, 2, 0.3)
    lay = sweep_layout(setup.nominal, cand)
    path = tmp_path / "track.yaml"
    path.write_text(procedure_yaml(lay, cand, "designed_sweeps", "a test design"))
    assert labtime.plan_seconds(path, STAND) == pytest.approx(swept_frames(lay, cand, setup.timing).seconds, rel=1e-9)


def test_a_written_sweep_procedure_runs_the_designs_frames(setup, tmp_path) -> None:
    """The designed sweeps run on the simulated stand: each frame its own point, at the angles (latched at mid-exposure),
    in the order and at the times the design computed its information and lab time from."""
    from metrostand.plugins.multifov.dataset import dataset_from_runlog
    from metrostand.session import run_procedure

    cand = SweepCandidate("outer", 4.5, 3, 2, 1, 1.5)
    lay = sweep_layout(setup.nominal, cand)
    frames = swept_frames(lay, cand, setup.timing)
    path = tmp_path / "track.yaml"
    path.write_text(procedure_yaml(lay, cand, "designed_sweeps", "a test design").replace(
        '  - analysis: {name: multifov_calibration, json: "${result}"}\n', ""))
    _, log = run_procedure(path, STAND, out=tmp_path / "run.mcap", seed=2, echo=lambda s: None)
    got, track = dataset_from_runlog(log).frames, frames.track()
    assert len(track.fov) * 0.99 < len(got.fov) <= len(track.fov)  # frames whose star left the image hold no spot
    row = {(f, p): i for i, (f, p) in enumerate(zip(track.fov.tolist(), track.point.tolist()))}
    mine = np.array([row[(f, p)] for f, p in zip(got.fov.tolist(), got.point.tolist())])
    assert np.all(np.diff(mine) > 0)  # in the design's order
    assert np.max(np.abs(got.angles_deg - track.angles_deg[mine])) <= 1.1e-5  # the encoder's 1e-5 deg step
    # and at the design's times: the run's clock is the design's timeline but for the first move (from wherever the
    # table rests: the dry run, not knowing it, counts none)
    lag = got.t_s - track.frame_t[mine, 0]
    print(f"run's exposure starts - design's: {lag.min():.9f} .. {lag.max():.9f} s")
    assert np.ptp(lag) < 1e-6


def test_smear_lowers_the_information_along_the_motion_only() -> None:
    rng = np.random.default_rng(5)
    J = rng.normal(size=(4, 2, 3))
    smear = np.array([[3.0, 0.0], [0.0, 0.0], [0.0, -2.0], [1.0, 1.0]])
    W = inf.whiten(J, np.full(4, 9.0), 0.05, smear)
    k = inf.smear_factor(np.linalg.norm(smear, axis=1))
    assert k[1] == 1.0 and np.all(k[[0, 2, 3]] > 1.0)
    scale = 3.0 / 0.05
    assert np.allclose(W[0], scale * J[0] * np.array([[1 / k[0]], [1.0]]))
    assert np.allclose(W[1], scale * J[1])
    assert np.allclose(W[2], scale * J[2] * np.array([[1.0], [1 / k[2]]]))
    e = np.array([1.0, 1.0]) / np.sqrt(2)  # a diagonal smear: its covariance is σ²(I + (k² − 1) e eᵀ)
    cov = (0.05 ** 2 / 9.0) * (np.eye(2) + (k[3] ** 2 - 1) * np.outer(e, e))
    assert np.allclose(W[3].T @ W[3], J[3].T @ np.linalg.inv(cov) @ J[3])


def test_predicted_sigma_is_the_estimators_cramer_rao_bound(setup) -> None:
    from metrostand.plugins.multifov.estimator import calibrate
    from metrostand.plugins.multifov.simulate import simulate_dataset

    cand = Candidate(half_width_deg=4.5, side=5, inner_stations=2, frames=12)
    track, _ = timed_track(layout(setup.nominal, cand), cand, setup.timing)
    res = calibrate(simulate_dataset(setup.nominal, setup.truth, seed=3, sigma_px=setup.sigma_px, points=track))
    model, p = res.model, res.stage2.p
    obs = res.obs
    keys = inf.base_keys(model)
    frames = np.full(len(obs), cand.frames)
    A = inf.information(inf.unit_jacobian(model, p, obs), frames, setup.sigma_px, [model.layout.index[k] for k in keys])
    pred = inf.predict_sigma(model, p, A, keys)
    crb = {k: res.stage2.crb_sigma[model.layout.index[k]] for k in keys}
    assert all(pred.sigma[k] == pytest.approx(crb[k], rel=1e-6) for k in keys)
    structure = res.structure()
    for key, s in structure.items():
        for a in ("yaw", "pitch", "roll"):
            assert pred.sigma[f"{key}.{a}"] == pytest.approx(s["euler_cramer_rao_rad"][a], rel=1e-4)


def test_sweep_information_is_the_estimators_cramer_rao_bound(setup) -> None:
    """A swept data set (every frame its own point at its mid-exposure angles) fitted by the estimator: its Cramér–Rao σ
    are the design's prediction from the same frames (the simulated sensor's σ is not raised by smear)."""
    from metrostand.plugins.multifov.estimator import calibrate
    from metrostand.plugins.multifov.simulate import simulate_dataset

    cand = SweepCandidate("outer", 4.5, 3, 2, 1, 0.6)
    lay = sweep_layout(setup.nominal, cand)
    track, _ = track_of(lay, cand, setup.timing)
    rows = np.column_stack([track.fov, track.angles_deg])
    assert track.frame_t.shape[1] == 1 and len(np.unique(rows, axis=0)) == len(rows)  # every frame at its own angles
    res = calibrate(simulate_dataset(setup.nominal, setup.truth, seed=4, sigma_px=setup.sigma_px, points=track))
    model, p, obs = res.model, res.stage2.p, res.obs
    assert len(track.fov) * 0.99 < len(obs) <= len(track.fov)  # every frame its own row (those whose star left the image dropped)
    keys = inf.base_keys(model)
    A = inf.information(inf.unit_jacobian(model, p, obs), np.ones(len(obs)), setup.sigma_px, [model.layout.index[k] for k in keys])
    pred = inf.predict_sigma(model, p, A, keys)
    crb = {k: res.stage2.crb_sigma[model.layout.index[k]] for k in keys}
    assert all(pred.sigma[k] == pytest.approx(crb[k], rel=1e-6) for k in keys)


def test_monte_carlo_on_a_dask_cluster_matches_the_process_pool(setup) -> None:
    from distributed import LocalCluster

    cand = Candidate(half_width_deg=4.5, side=5, inner_stations=1, frames=10)
    track, _ = timed_track(layout(setup.nominal, cand), cand, setup.timing)
    args = (setup.nominal, setup.truth, track, setup.sigma_px, 4, 7)
    local = verify.run(*args, workers=2)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        remote = verify.run(*args, scheduler=cluster.scheduler_address)
    assert remote == local
    assert len({r["f[1]"][0] for r in local}) == 4  # four different trials, not one repeated


@pytest.mark.parametrize("eid", sorted(__import__("metrostand.plugins.design.effects_check", fromlist=["x"]).HIDDEN))
def test_effects_the_papers_track_hides_are_named_on_the_designed_track(eid, doc, setup) -> None:
    from metrostand.plugins.design.effects_check import HIDDEN, check

    track, _ = track_of(doc["layout"], doc["track"], setup.timing)
    r = check(setup.nominal, setup.truth, track, setup.sigma_px, {"id": eid, **HIDDEN[eid]}, seed=21)
    assert r["named"], r["causes"]
    assert r["within_2sigma"], r["structure_z"]


def test_designed_points_stay_on_the_image_at_the_truth_and_the_prediction_holds_there(doc, setup) -> None:
    """The a-priori edge margin (plugins/design/margin.py) covers the simulated truth's offsets from the nominal values
    (star, install, mounting, principal point, focal length): no designed point of any FOV puts its star off the image
    (with the former fixed 40 px: 3 of FOV 1's and 3 of FOV 3's), and the design's predicted σ over the paper's holds
    at the truth: the Monte Carlo's Cramér–Rao σ, design over paper, within 2/√200 (what the issue's 200-trial Monte
    Carlo resolves of an RMSE ratio) of the prediction (before: q2[1] 28 % off), and its errors at those σ (pooled over
    quantities, within 3 standard errors of the trials' own scatter)."""
    from metrostand.plugins.multifov.model import Observations
    from metrostand.plugins.multifov.simulate import geometry_of, truth_model, visible

    model, p = truth_model(geometry_of(setup.nominal), setup.truth)
    track, _ = track_of(doc["layout"], doc["track"], setup.timing)
    obs = Observations(track.fov, track.angles_deg, np.zeros(len(track.fov)))
    uv, _ = model.predict(p, obs)
    lost = {int(f): int(np.sum(~visible(model, p, obs, uv)[track.fov == f])) for f in np.unique(track.fov)}
    assert set(lost) == {1, 2, 3} and not any(lost.values()), lost
    trials = 20
    paper, _ = timed_track(layout(setup.nominal, PAPER), PAPER, setup.timing)
    mc = {name: verify.run(setup.nominal, setup.truth, t, setup.sigma_px, trials, 5, workers=2)
          for name, t in (("design", track), ("paper", paper))}
    crb = {name: verify.summarise(r) for name, r in mc.items()}
    predicted = doc["design"]["sigma_over_paper"]
    off = {q: crb["design"][q]["crb"] / crb["paper"][q]["crb"] / predicted[q] - 1 for q in predicted}
    worst = max(off, key=lambda q: abs(off[q]))
    print(f"Cramér–Rao σ design / paper at the truth over the predicted ratio - 1: worst {off[worst]:+.4f} ({worst})")
    assert abs(off[worst]) < 2 / np.sqrt(200), off
    for name, res in mc.items():  # per trial the mean of (error / its Cramér–Rao σ)² over the quantities
        z2 = np.array([np.mean([r[q][0] ** 2 / r[q][1] ** 2 for q in predicted]) for r in res])
        print(f"{name}: RMSE over Cramér–Rao σ pooled over {len(predicted)} quantities, {trials} trials: {np.sqrt(z2.mean()):.3f}")
        assert abs(z2.mean() - 1) < 3 * z2.std(ddof=1) / np.sqrt(trials)


def test_the_edge_margin_follows_the_stated_a_priori_uncertainty(setup) -> None:
    """``--a-priori`` (design's ``a_priori``) replaces the defaults: a measured principal point and an aligned collimator
    narrow every FOV's margin and keep more of the image; twice the k, twice the margin (above its floor)."""
    from metrostand.plugins.design.margin import DEFAULT, given, summary
    from metrostand.plugins.design.tracks import nominal_model

    tight = given([("star_deg", 0.05), ("principal_point_px", 5.0)])
    pool = Candidate(5.0, 9, 2)
    lays = {name: layout(setup.nominal, pool, prior=prior) for name, prior in (("default", DEFAULT), ("tight", tight))}
    assert len(lays["tight"].angles()) > len(lays["default"].angles())
    model, p = nominal_model(setup.nominal)
    at = lays["default"]
    m = {name: summary(model, p, at.fovs, at.points, prior)["fovs"] for name, prior in
         (("default", DEFAULT), ("tight", tight), ("k6", given([("k", 6.0)])))}
    for f in m["default"]:
        for ax in ("u_px", "v_px"):
            assert m["tight"][f][ax][1] < m["default"][f][ax][0]
            assert m["k6"][f][ax] == pytest.approx([2 * v for v in m["default"][f][ax]], rel=1e-12)


def test_a_raster_that_cannot_determine_the_parameters_is_refused_not_a_nan(setup) -> None:
    """3 lines along middle over ±4.5° at two stations: the edge margin leaves one line a station, whose information is singular
    to working precision (some variances came out negative, σ NaN); the search refuses it instead of comparing NaNs."""
    import warnings

    from metrostand.plugins.design import search as S

    problem = S.Problem(setup.nominal, setup.timing, setup.sigma_px, {}, [], {}, 0.5)
    problem.targets = {k: 0.8 * v for k, v in S.paper_reference(problem)[0].targeted().items()}
    cand = SweepCandidate("middle", 4.5, 3, 2, 1, S.START_RATE_DEG_S)
    assert sweep_layout(setup.nominal, cand).lines() == 6  # one line a station of each FOV
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ev = S.evaluate((problem, cand))
    assert not ev.feasible and ev.why == "the track cannot determine the base parameters"


def test_a_tighter_a_priori_lets_the_search_try_and_pick_a_wider_raster(setup) -> None:
    """The rasters' half widths follow the usable field the edge margin leaves: at the default a-priori the search's
    4.25° and 4.5°; a measured principal point and an aligned collimator leave more of the image, so it tries a wider
    raster too, and among outer-axis rasters of 4 lines at 4 stations picks it, faster than any the default widths give."""
    from metrostand.plugins.design import search as S
    from metrostand.plugins.design.margin import DEFAULT, given
    from metrostand.plugins.design.sweeps import field_half_width

    tight = given([("star_deg", 0.05), ("principal_point_px", 5.0)])
    field = {name: field_half_width(setup.nominal, prior) for name, prior in (("default", DEFAULT), ("tight", tight))}
    widths = {name: S.sweep_half_widths(f) for name, f in field.items()}
    print(f"usable half field {field}; half widths tried {widths}")
    assert widths["default"] == (4.25, 4.5)  # the grid the default results were measured with
    assert field["tight"] > field["default"] and max(widths["tight"]) > max(widths["default"])
    problem = S.Problem(setup.nominal, setup.timing, setup.sigma_px, {}, [], {}, 0.5, prior=tight)
    problem.targets = {k: 0.8 * v for k, v in S.paper_reference(problem)[0].targeted().items()}
    rasters = {"axis": ("outer",), "lines": (4,), "inner_stations": (4,), "passes": (1,)}
    best = {name: S.search(problem, S.sweep_candidates(f, rasters), workers=1)[0] for name, f in field.items()}
    print({name: (b.candidate.half_width_deg, round(b.seconds)) for name, b in best.items()})
    assert best["tight"].candidate.half_width_deg == max(widths["tight"])
    assert best["tight"].seconds < best["default"].seconds


def test_grids_and_pools_follow_the_usable_field(setup) -> None:
    """The grids' half widths span the usable field from its narrow side to its wide one, the bound's pool covers the
    wide one and the line pool reaches a step beyond the widest raster: at the default margin the widths the default
    results were measured with (4.0–5.0°, 17 × 17 points of ±5.0°, 4.75°); a tighter a-priori uncertainty widens all
    of them, the pool at the same spacing beyond the 5.0° that cut the image it leaves."""
    from metrostand.plugins.design import search as S
    from metrostand.plugins.design.bound import pool_of
    from metrostand.plugins.design.margin import DEFAULT, given
    from metrostand.plugins.design.sweep_bound import line_pool_rasters
    from metrostand.plugins.design.sweeps import usable_field

    tight = given([("star_deg", 0.05), ("principal_point_px", 5.0)])
    got = {}
    for name, prior in (("default", DEFAULT), ("tight", tight)):
        field = usable_field(setup.nominal, prior)
        pool = pool_of(setup.nominal, prior)
        got[name] = (S.grid_half_widths(field), (pool.half_width_deg, pool.side, pool.step_deg),
                     {c.half_width_deg for c in line_pool_rasters(setup.nominal, prior)})
        assert pool.half_width_deg >= max(field.values()) and min(got[name][0]) <= min(field.values()) <= max(field.values()) <= max(got[name][0])
    print(got)
    assert got["default"] == ((4.0, 4.25, 4.5, 4.75, 5.0), (5.0, 17, 0.625), {4.75})
    assert min(got["tight"][0]) > 4.0 and got["tight"][2] == {4.75 + 0.25}
    assert got["tight"][1][0] > 5.0 and got["tight"][1][2] == 0.625  # wider, the same points and more


def test_progress_names_each_stage_and_counts_the_search_without_changing_the_design(doc, capsys) -> None:
    """``metrostand design`` on a log (no terminal): one line per stage on stderr; the search's candidates counted."""
    from metrostand.plugins.design.effects_check import hidden_scales
    from metrostand.progress import Progress

    class Counted(Progress):
        def __call__(self, done: int, total: int) -> None:
            counts.append((self.label, done, total))

    counts: list[tuple[str, int, int]] = []
    capsys.readouterr()
    again = design(STAND, grid=SMALL_GRID, sweep_grid=SMALL_SWEEPS, pool=SMALL_POOL, rounds=6, workers=1,
                   effect_scale=list(hidden_scales().items()), progress=Counted("design", bar=False))
    lines = capsys.readouterr().err.splitlines()
    n = again["search"]["candidates"]
    assert [ln.split(" s: ", 1)[1] for ln in lines] == [
        "effects on the pool", f"search: grids, sweeps ({n})", "best sweep, every frame", "information bound",
        "swept tracks' bound", "allocation"]
    assert all(ln.startswith("metrostand design: ") for ln in lines)
    assert counts == [("search: grids, sweeps", k, n) for k in range(1, n + 1)]
    same = {k: v for k, v in again.items() if k not in ("search", "layout", "track", "prior")}
    assert same == {k: v for k, v in doc.items() if k not in ("search", "layout", "track", "prior")}
    assert {k: v for k, v in again["search"].items() if k != "seconds"} == {k: v for k, v in doc["search"].items() if k != "seconds"}
