"""The ``sweep`` step: its compiled messages, the plan's time and limit checks, a swept run's mid-exposure angles,
its replay, and the calibration on a sweep-only track (against the bias of the capture-start angles)."""
from __future__ import annotations

import copy
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml

from metrostand.kinematics import AxisKinematics
from metrostand.plan import LimitViolation
from metrostand.plugins.multifov import protocols
from metrostand.plugins.multifov.checks import chi2_band
from metrostand.plugins.multifov.dataset import dataset_from_points, dataset_from_runlog, read_dataset, write_dataset
from metrostand.plugins.multifov.estimator import calibrate
from metrostand.plugins.multifov.simulate import truth_model
from metrostand.registry import default_registry
from metrostand.replay import replay
from metrostand.runlog import RunLogReader
from metrostand.session import prepare, run_procedure
from metrostand.validation import ValidationFailed
from test_rate_sim import CountingStage

ROOT = Path(__file__).resolve().parents[1]
STAND = ROOT / "procedures" / "stands" / "sim_paper_3fov.yaml"
SWEEP_PROC = ROOT / "procedures" / "multi_fov_sweep.yaml"
EXPOSURE_S, ACCEL = 0.1, 50.0  # the stand's sensor exposure and outer/middle accelerations


@pytest.fixture(scope="module")
def reg():
    return default_registry()


def _proc(tmp_path: Path, steps: list, name: str = "p.yaml") -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump({"name": "sweep_test", "steps": steps}, sort_keys=False), encoding="utf-8")
    return path


def _msgs(reg, path):
    return prepare(path, STAND, reg).messages


def test_sweep_compiles_to_core_messages(reg, tmp_path):
    steps = [{"select_fov": {"fov": 2}},
             {"sweep": {"axis": "outer", "from_deg": 34, "to_deg": 26, "rate_deg_s": 2.0, "at": {"middle": 1.5}}}]
    ms = _msgs(reg, _proc(tmp_path, steps))
    sweep = [m for m in ms if m.step_path.endswith("sweep")]
    head = [(m.command, m.args) for m in sweep[:3]]
    assert head[0][0] == "sweep" and head[0][1]["rate_deg_s"] == -2.0 and head[0][1]["accel_deg_s2"] == ACCEL
    # backed off by the ramp distance 2²/(2·50) = 0.04 deg beyond A against the motion; the station's inner angle kept
    assert head[1] == ("move", {"targets": {"outer": pytest.approx(34.04, abs=1e-12), "middle": 1.5, "inner": pytest.approx(-120.0)}})
    assert head[2] == ("rate_start", {"rates": {"outer": -2.0}})
    body = [m.command for m in sweep[3:-2]]
    n = int(8.0 / 2.0 / EXPOSURE_S)  # floor(|B-A| / |R| / frame period) = 40
    assert body == ["point_begin", "capture", "sweep_angle", "point_end"] * n
    assert [(m.command, m.args) for m in sweep[-2:]] == [("rate_hold", {"seconds": 4.0}), ("rate_stop", {"axes": ["outer"]})]
    begins = [m for m in sweep if m.command == "point_begin"]
    assert [m.args["tags"]["index"] for m in begins] == list(range(n))
    assert {m.args["tags"]["sweep"] for m in begins} == {"outer -2 deg/s"} and {m.args["tags"]["fov"] for m in begins} == {2}
    assert {m.args["frames"] for m in sweep if m.command == "capture"} == {1}
    assert {m.args["exposure_s"] for m in sweep if m.command == "sweep_angle"} == {EXPOSURE_S}


def test_fewer_frames_are_spread_over_the_line_and_too_many_refused(reg, tmp_path):
    base = {"axis": "middle", "from_deg": -1, "to_deg": 1, "rate_deg_s": 1.0, "at": {"outer": 30, "inner": 0}}
    ms = [m for m in _msgs(reg, _proc(tmp_path, [{"sweep": {**base, "frames": 4, "test_every": 2}}])) if m.command != "sweep"]
    assert [m.command for m in ms].count("capture") == 4
    assert [m.args["seconds"] for m in ms if m.command == "sleep"] == [pytest.approx(0.4)] * 3  # 2 s / 4 frames - 0.1 s
    assert [m.args["tags"]["role"] for m in ms if m.command == "point_begin"] == ["cal", "test", "cal", "test"]
    with pytest.raises(ValidationFailed, match="at most 20"):
        _msgs(reg, _proc(tmp_path, [{"sweep": {**base, "frames": 21}}]))
    for bad, what in (({"rate_deg_s": 0}, "rate_deg_s other than 0"), ({"to_deg": -1}, "from_deg other than to_deg"),
                      ({"at": {"middle": 0}}, "swept axis middle")):
        with pytest.raises(ValidationFailed, match=what):
            _msgs(reg, _proc(tmp_path, [{"sweep": {**base, **bad}}]))


def test_dry_run_time_is_the_moves_ramps_and_lines(reg, tmp_path):
    """The plan's duration of two sweeps: each move to its backed-off start (trapezoid + settle), ramp up, the line
    at the rate, ramp down + settle, by the axis' kinematics."""
    k = AxisKinematics(20.0, ACCEL, 0.2)
    lines = [(26.0, 34.0, 1.0, 0.0), (34.0, 26.0, 2.5, 1.0)]  # from, to, rate, middle
    steps = [{"move": {"outer": 20.0, "middle": 0.0, "inner": 0.0}}]
    steps += [{"sweep": {"axis": "outer", "from_deg": a, "to_deg": b, "rate_deg_s": r, "at": {"middle": mid, "inner": 0.0}}}
              for a, b, r, mid in lines]
    plan, _ = run_procedure(_proc(tmp_path, steps), STAND, registry=reg, dry_run=True, echo=lambda s: None)
    expected, here = 0.0, {"outer": 20.0, "middle": 0.0}
    for a, b, r, mid in lines:
        d = r * r / (2 * ACCEL)
        start = a - np.sign(b - a) * d
        expected += max(k.move_time(abs(start - here["outer"])), k.move_time(abs(mid - here["middle"]))) + k.settle_s
        expected += r / ACCEL + abs(b - a) / r + r / ACCEL + k.settle_s
        here = {"outer": b + np.sign(b - a) * d, "middle": mid}
    assert plan.duration_s == pytest.approx(expected, rel=1e-12)
    assert plan.points == int(8 / 1.0 / EXPOSURE_S) + int(8 / 2.5 / EXPOSURE_S)


@pytest.mark.parametrize("a, b, what", [(60.0, 50.0, "target 60.01 deg outside the soft limits"),
                                        (50.0, 60.0, "would turn to 60.01 deg during the rate segment")])
def test_limits_cover_the_backed_off_start_and_the_ramp_down(reg, tmp_path, a, b, what):
    steps = [{"sweep": {"axis": "outer", "from_deg": a, "to_deg": b, "rate_deg_s": 1.0, "at": {"middle": 0, "inner": 0}}}]
    out = tmp_path / "run.mcap"
    with pytest.raises(LimitViolation, match=what):
        run_procedure(_proc(tmp_path, steps), STAND, registry=reg, out=out, echo=lambda s: None)
    assert not out.exists()  # refused before the stand was built: nothing moved, no run log


class PlainStage(CountingStage):
    """The counting sim turntable without its latch (as a polled controller that reports positions only) unless
    ``latch``; ``accel`` overrides its limits' acceleration (a device that ramps otherwise than the stand file says)."""

    def __init__(self, settings, ctx, accel=None, latch=False):
        super().__init__(settings, ctx)
        self.latch = latch
        self.limits = {a: replace(lim, max_accel_deg_s2=accel or lim.max_accel_deg_s2) for a, lim in self.limits.items()}

    def __getattr__(self, item):
        if item == "position_at" and not self.__dict__.get("latch"):
            raise AttributeError(item)
        return super().__getattr__(item)


@pytest.mark.parametrize("accel, what", [(None, "cannot report its angles at a past instant"),
                                         (25.0, "ramps at 25 deg/s², the sweep's back-off assumed 50 deg/s²")])
def test_a_stage_that_cannot_latch_or_ramps_otherwise_is_refused_before_anything_moves(reg, tmp_path, accel, what):
    steps = [{"move": {"outer": 20.0, "middle": 0.0, "inner": 0.0}},
             {"sweep": {"axis": "outer", "from_deg": 26, "to_deg": 34, "rate_deg_s": 1.0}}]
    built = []

    def factory(settings, ctx):
        built.append(PlainStage(settings, ctx, accel, latch=accel is not None))  # with an accel: only that is off
        return built[-1]

    with pytest.raises(LimitViolation, match=what):
        run_procedure(_proc(tmp_path, steps), STAND, registry=reg, out=tmp_path / "run.mcap", factories={"turntable": factory},
                      echo=lambda s: None)
    assert built and built[-1].motions == 0


@pytest.fixture(scope="module")
def swept_run(reg, tmp_path_factory):
    """The sample procedure (sweeps only, 3 FOVs) on the simulated paper stand."""
    out = tmp_path_factory.mktemp("sweep") / "run.mcap"
    result, path = run_procedure(SWEEP_PROC, STAND, registry=reg, out=out, seed=5, echo=lambda s: None)
    return result, Path(path)


def _reads(path: Path, op: str) -> dict[int, dict]:
    return {d["point"]: d for d in RunLogReader(path).iter_topic("/stage/turntable/state") if d["op"] == op}


def test_swept_frames_carry_their_mid_exposure_angles(swept_run, tmp_path):
    result, path = swept_run
    starts, latched = _reads(path, "position"), _reads(path, "position_at")
    ds = read_dataset(write_dataset(dataset_from_runlog(path), tmp_path / "export"))
    assert len(ds.frames) == len(result.points) == 3 * (9 + 5) * 80
    assert np.all(np.bincount(ds.frames.fov * 10_000 + ds.frames.point)[ds.frames.fov * 10_000 + ds.frames.point] == 1)
    by_seq = {p.seq: p for p in result.points}
    for p in result.points[:160]:  # the first two lines (FOV 1, outer +1 and -1 deg/s)
        r = p.readings[0]
        axis, rate = p.tags["sweep"].split()[0], float(p.tags["sweep"].split()[1])
        assert latched[p.seq]["t_s"] == pytest.approx(r.t_s[0] + EXPOSURE_S / 2, abs=1e-12)
        mid = p.angles_deg[axis]
        assert mid - starts[p.seq]["angles_deg"][axis] == pytest.approx(rate * EXPOSURE_S / 2, abs=1.1e-5)  # encoder 1e-5 deg
    # frame k of a line starts k frame periods after the axis passed A: its mid angle A + R (k + 1/2) E
    first = [p for p in result.points if p.step_path == result.points[80].step_path]
    a = 34.0
    got = np.array([p.angles_deg["outer"] for p in first])
    assert np.allclose(got, a - 1.0 * (np.arange(80) + 0.5) * EXPOSURE_S, atol=1.1e-5)
    assert by_seq[first[0].seq].tags["sweep"] == "outer -1 deg/s"


def test_swept_run_replays_without_divergence(swept_run):
    rep = replay(swept_run[1])
    assert rep.ok, (rep.divergence, rep.analysis_diffs[:3])
    assert rep.points == len(swept_run[0].points)


def _truth() -> dict:
    settings = yaml.safe_load(STAND.read_text(encoding="utf-8"))["devices"]["sensor"]["settings"]
    _, truth = protocols.builtin(settings["builtin"])
    truth.update(copy.deepcopy(settings["truth"]))
    return truth


def _pulls(ds) -> tuple[np.ndarray, float, tuple[float, float]]:
    res = calibrate(ds)
    _, p_true = truth_model(ds.geometry(), _truth())
    free = res.stage2.free
    return np.abs(res.p[free] - p_true[free]) / res.stage2.sigma[free], res.stage2.chi2_dof, chi2_band(res.stage2.dof)


def test_sweep_only_track_calibrates_to_the_truth_and_capture_start_angles_bias_it(swept_run):
    """Mid-exposure angles: every free parameter within 4σ of the hidden truth, χ²/dof in its 99.9 % band. The
    same frames at the angles read at each capture's start (R·E/2 = 0.05 deg behind): the fit is biased."""
    result, path = swept_run
    nominal = yaml.safe_load(STAND.read_text(encoding="utf-8"))["nominal"]["multifov"]
    pulls, chi2, (lo, hi) = _pulls(dataset_from_runlog(path))
    assert pulls.max() < 4.0 and lo <= chi2 <= hi, (pulls.max(), chi2)
    starts = _reads(path, "position")
    at_start = [copy.copy(p) for p in result.points]
    for p in at_start:
        p.angles_deg = dict(starts[p.seq]["angles_deg"])
    biased, chi2_b, _ = _pulls(dataset_from_points(at_start, nominal))
    assert biased.max() > 10.0 or chi2_b > hi, (biased.max(), chi2_b)
    print(f"mid-exposure: max pull {pulls.max():.2f}, chi2/dof {chi2:.3f} (band {lo:.3f}-{hi:.3f}); "
          f"capture start: max pull {biased.max():.1f}, chi2/dof {chi2_b:.3f}")


@pytest.mark.parametrize("axis, start", [("outer", (26.0, 4.0, 0.0)), ("middle", (34.0, -4.0, 0.0))])
def test_smear_of_the_sample_lines_does_not_bias_the_centroid(axis, start):
    """The sample procedure's lines at 1 deg/s (the image corners): the spot moves by ~17-21 px during each exposure,
    and the smeared centroid is the mid-exposure angles' within 1e-3 px (noise off)."""
    from metrostand.clock import SimClock
    from metrostand.plugins.multifov.model import Observations
    from metrostand.plugins.multifov.sim_sensor import SimMultiFovSensor
    from metrostand.plugins.multifov.spots import frames_of
    from metrostand.plugins.sim.light import SimStarSimulator
    from metrostand.plugins.sim.turntable import SimTurntable

    clock = SimClock()
    stage, light = SimTurntable("table", clock, {}), SimStarSimulator("star")
    light.set_on(True)
    sensor = SimMultiFovSensor("cam", {"mounted_on": "table", "centroid_sigma_px": 0.0}, clock, stage, light, seed=1)
    stage.move_to(dict(zip(("outer", "middle", "inner"), start))).wait(60)
    stage.start_rate({axis: 1.0}).wait(60)
    n = 80
    t = clock.now() + EXPOSURE_S * np.arange(n)
    frames = frames_of(sensor.capture(n))
    seen = [i for i, f in enumerate(frames) if f.spots]
    assert len(seen) > 70
    uv = np.array([(frames[i].spots[0].u_px, frames[i].spots[0].v_px) for i in seen])
    kin = stage.kinematics
    ang = lambda dt: np.array([[kin[a].true_position(ti + dt) for a in ("outer", "middle", "inner")] for ti in t[seen]])  # noqa: E731
    at = lambda a: sensor.model.predict(sensor.p, Observations(np.ones(len(a), int), a, t[seen]))[0]  # noqa: E731
    smear_px = np.linalg.norm(at(ang(0.0)) - at(ang(EXPOSURE_S)), axis=1)
    assert smear_px.min() > 15.0
    assert np.abs(uv - at(ang(EXPOSURE_S / 2))).max() < 1e-3


def test_a_sweep_on_the_emulated_scpi_turntable_is_refused_before_anything_moves(reg, tmp_path):
    """The emulated controllers have a rate mode but no latch: the run refuses the sweep once the stand is built,
    before any motion, and writes no run log."""
    steps = [{"light": {"on": True, "level": 1.0}}, {"select_fov": {"fov": 1}},
             {"sweep": {"axis": "outer", "from_deg": 29, "to_deg": 31, "rate_deg_s": 1.0}}]
    out = tmp_path / "run.mcap"
    with pytest.raises(LimitViolation, match="cannot report its angles at a past instant"):
        run_procedure(_proc(tmp_path, steps), ROOT / "procedures" / "stands" / "emu_serial.yaml", registry=reg, out=out,
                      echo=lambda s: None)
    assert not out.exists()


def test_pairwise_errors_in_blocks_equal_the_whole_matrix(monkeypatch):
    """Section 6 over many points (a swept track's test frames) is computed in blocks of rows: the same RMS as in one
    block (the whole pair matrix), for blocks of one row and of a few rows."""
    from metrostand.plugins.multifov import metrics
    from metrostand.plugins.multifov.simulate import simulate_dataset

    nominal, truth = protocols.builtin("paper3")
    res = calibrate(simulate_dataset(nominal, truth, frames_per_point=1, step_deg=1.0, seed=2))
    whole = res.metrics()
    assert whole["points"] > 30 and set(whole["inter_fov_rad"]) == {"1-2", "1-3", "2-3"}
    for block in (1, 50):
        monkeypatch.setattr(metrics, "PAIR_BLOCK", block)
        blocked = res.metrics()
        for kind in ("intra_fov_rad", "inter_fov_rad"):
            assert blocked[kind] == pytest.approx(whole[kind], rel=1e-12)


def test_a_run_resumed_inside_a_sweep_spins_up_again(reg, tmp_path):
    """Ctrl-C after the 15th frame of a line, then --resume: the stage (restored at rest) is spun up again before the
    remaining frames, so they are swept too (each latched angle R·E/2 past its capture-start read)."""
    import os
    import signal

    from metrostand.runner import RunAborted

    steps = [{"light": {"on": True, "level": 1.0}}, {"select_fov": {"fov": 1}},
             {"sweep": {"axis": "outer", "from_deg": 28, "to_deg": 32, "rate_deg_s": 2.0}}]
    proc = _proc(tmp_path, steps)

    def progress(done, total):
        if done == 15:
            os.kill(os.getpid(), signal.SIGINT)

    with pytest.raises(RunAborted):
        run_procedure(proc, STAND, registry=reg, out=tmp_path / "cut.mcap", progress=progress, echo=lambda s: None)
    assert len(RunLogReader(tmp_path / "cut.mcap").points()) == 15
    result, out = run_procedure(proc, STAND, registry=reg, out=tmp_path / "resumed.mcap", resume=tmp_path / "cut.mcap",
                                echo=lambda s: None)
    assert len(result.points) == 20
    starts, latched = _reads(Path(out), "position"), _reads(Path(out), "position_at")
    after = [p for p in result.points if p.seq >= 15]
    assert len(after) == 5 and all(p.seq in latched for p in after)
    lag = [p.angles_deg["outer"] - starts[p.seq]["angles_deg"]["outer"] for p in after]
    assert lag == pytest.approx([2.0 * EXPOSURE_S / 2] * 5, abs=1.1e-5)
