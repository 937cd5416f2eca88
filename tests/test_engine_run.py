"""The engine on a simulated stand: points, run log, dry-run limits, teardown on fault and Ctrl-C, resume."""
from __future__ import annotations

import json
import os
import signal
from pathlib import Path

import pytest

import engine_fakes
from engine_fakes import measured
from metrostand.plugins.multifov.spots import frames_of, point_uv
from metrostand.plan import LimitViolation
from metrostand.procedure import compile_procedure, load_procedure
from metrostand.records import PointRecord
from metrostand.registry import Registry
from metrostand.runlog import RunLogReader
from metrostand.runner import RunAborted
from metrostand.session import run_procedure
from metrostand.stand import load_stand
from metrostand.status import DeviceError
from metrostand.plugins.sim.turntable import make_turntable

FILES = Path(__file__).parent / "engine_files"
PROC, STAND = FILES / "small_grid.yaml", FILES / "stand_fake_3fov.yaml"
SMALL = {"fovs": [1, 2], "half_width_deg": 0.5, "step_deg": 0.5, "frames": 2}


@pytest.fixture(scope="module")
def reg() -> Registry:
    return Registry(extra_plugins=[engine_fakes])


def _run(reg, tmp_path, name="run.mcap", **kw):
    kw.setdefault("sets", SMALL)
    kw.setdefault("seed", 7)
    return run_procedure(PROC, STAND, registry=reg, out=tmp_path / name, echo=lambda s: None, **kw)


class CountingStage:
    """Wraps the sim turntable; counts the motion commands that reach it, can fail on the n-th move."""

    def __init__(self, settings, ctx, fail_at: int | None = None):
        self.inner = make_turntable(settings, ctx)
        self.name, self.axes, self.limits = ctx.name, self.inner.axes, self.inner.limits
        self.moves, self.stops, self.fail_at = 0, 0, fail_at

    def move_to(self, targets):
        self.moves += 1
        if self.fail_at is not None and self.moves >= self.fail_at:
            raise DeviceError(self.name, "servo amplifier fault")
        return self.inner.move_to(targets)

    def stop(self):
        self.stops += 1
        self.inner.stop()

    def __getattr__(self, item):
        return getattr(self.inner, item)


def test_compiled_grid_is_a_zigzag_around_the_fov_station(reg):
    proc = load_procedure(PROC, reg)
    stand = load_stand(STAND, reg)
    msgs = list(compile_procedure(proc, stand, proc.resolve(SMALL), reg))
    moves = [m for m in msgs if m.command == "move"]
    assert moves[0].args["targets"] == {"outer": 30.0, "middle": 0.0, "inner": 0.0}  # FOV 1 station: -pitch, 0, -yaw
    grid = [(m.args["targets"]["outer"], m.args["targets"]["middle"]) for m in moves[1:10]]
    assert grid == [(29.5, -0.5), (29.5, 0.0), (29.5, 0.5), (30.0, 0.5), (30.0, 0.0), (30.0, -0.5),
                    (30.5, -0.5), (30.5, 0.0), (30.5, 0.5)]
    assert moves[10].args["targets"] == {"outer": 30.0, "middle": 0.0, "inner": -120.0}
    begins = [m for m in msgs if m.command == "point_begin"]
    assert [b.args["tags"]["role"] for b in begins[:10]] == ["cal"] * 4 + ["test"] + ["cal"] * 4 + ["cal"]
    assert [b.args["tags"]["index"] for b in begins[8:11]] == [8, 0, 1] and begins[9].args["tags"]["fov"] == 2
    assert begins[9].step_path == "steps[1].loop[fov=2].steps[1].grid"


def test_run_records_points_log_and_teardown(reg, tmp_path, fsyncs):
    result, out = _run(reg, tmp_path)
    assert len(result.points) == 18 and result.status == "completed"
    assert len(fsyncs) == 1  # a simulated stand's log is flushed per point, synced to disk at the close
    p = result.points[4]
    assert p.tags == {"fov": 1, "index": 4, "role": "test"} and (p.index, p.role) == (4, "test")
    assert p.angles_deg == pytest.approx(p.commanded_deg, abs=1e-5)
    frames = frames_of(p.readings)
    assert point_uv(p).shape == (2, 2) and frames[1].t_s > frames[0].t_s
    res = json.loads((tmp_path / "run" / "result.json").read_text())  # beside the log, in the folder named for it
    assert res == result.analyses["mean_spots"] and set(res["fovs"]) == {"1", "2"}
    log = RunLogReader(out)
    assert not log.truncated
    assert {"/procedure/events", "/stage/turntable/command", "/stage/turntable/state", "/light/star/state",
            "/sensor/sensor/readings", "/run/point", "/analysis/mean_spots"} <= set(log.topics())
    assert [measured(q) for q in log.points()] == [measured(q) for q in result.points]
    assert log.run_info()["seed"] == 7 and log.run_info()["parameters"]["frames"] == 2
    assert log.attachments["procedure"] == PROC.read_bytes() and log.attachments["stand"] == STAND.read_bytes()
    events = [e["event"] for e in log.iter_topic("/procedure/events")]
    assert events[0] == "run_start" and events[-1] == "teardown" and "run_end" in events
    assert list(log.iter_topic("/stage/turntable/command"))[-1]["op"] == "stop"
    assert list(log.iter_topic("/light/star/state"))[-1]["state"]["on"] is False


def test_dry_run_rejects_out_of_limit_targets_before_any_motion(reg, tmp_path):
    stages: list[CountingStage] = []

    def factory(settings, ctx):
        stages.append(CountingStage(settings, ctx))
        return stages[-1]

    lines: list[str] = []
    with pytest.raises(LimitViolation) as ei:
        run_procedure(PROC, STAND, registry=reg, sets={**SMALL, "half_width_deg": 16.0, "step_deg": 4.0}, dry_run=True,
                      factories={"turntable": factory}, echo=lines.append)
    assert "step steps[1].loop[fov=1].steps[1].grid, point 72: stage 'turntable' axis outer target 46 deg outside the soft limits [-45, 45]" in str(ei.value)
    assert "estimated duration" in lines[0] and "REJECTED" in lines[0]
    with pytest.raises(LimitViolation):  # a real run checks the whole plan first, too
        run_procedure(PROC, STAND, registry=reg, out=tmp_path / "x.mcap", sets={**SMALL, "half_width_deg": 16.0, "step_deg": 4.0},
                      factories={"turntable": factory})
    assert len(stages) == 2 and all(s.moves == 0 for s in stages)
    assert not (tmp_path / "x.mcap").exists()


def test_dry_run_estimates_duration_from_kinematics(reg):
    lines: list[str] = []
    plan, out = run_procedure(PROC, STAND, registry=reg, sets=SMALL, dry_run=True, echo=lines.append)
    assert out is None and plan.points == 18
    # 18 points: 0.5 s settle + 0.2 s axis settle + 2 frames x 0.05 s each, plus the moves themselves
    assert plan.duration_s > 18 * (0.5 + 0.2 + 0.1)
    assert "steps[1].loop[fov=2].steps[1].grid" in lines[0]


def test_device_fault_runs_the_teardown(reg, tmp_path):
    stages: list[CountingStage] = []

    def factory(settings, ctx):
        stages.append(CountingStage(settings, ctx, fail_at=6))
        return stages[-1]

    with pytest.raises(DeviceError, match="servo amplifier fault"):
        _run(reg, tmp_path, factories={"turntable": factory})
    log = RunLogReader(tmp_path / "run.mcap")
    assert not log.truncated and len(log.points()) == 4  # the 6th move is the 5th point's
    events = [e["event"] for e in log.iter_topic("/procedure/events")]
    assert events[-2:] == ["fault", "teardown"]
    assert stages[0].stops >= 1
    assert list(log.iter_topic("/light/star/state"))[-1]["state"]["on"] is False


def test_ctrl_c_without_a_terminal_aborts_with_teardown(reg, tmp_path):
    def progress(done, total):
        if done == 3:
            os.kill(os.getpid(), signal.SIGINT)

    with pytest.raises(RunAborted, match="interrupted at step steps"):
        _run(reg, tmp_path, progress=progress)
    log = RunLogReader(tmp_path / "run.mcap")
    assert not log.truncated and len(log.points()) == 3
    assert [e["event"] for e in log.iter_topic("/procedure/events")][-2:] == ["abort", "teardown"]


def test_ctrl_c_pause_then_resume_continues(reg, tmp_path):
    answers = iter(["p", "r"])
    asked: list[str] = []

    def ask(prompt):
        asked.append(prompt)
        return next(answers)

    def progress(done, total):
        if done == 2:
            os.kill(os.getpid(), signal.SIGINT)

    result, _ = _run(reg, tmp_path, progress=progress, ask=ask)
    assert len(result.points) == 18 and "[p]ause" in asked[0] and asked[1].startswith("paused")


def test_resume_after_a_fault_gives_identical_points(reg, tmp_path):
    full, _ = _run(reg, tmp_path, name="full.mcap")

    def factory(settings, ctx):
        return CountingStage(settings, ctx, fail_at=13)

    with pytest.raises(DeviceError):
        _run(reg, tmp_path, name="cut.mcap", factories={"turntable": factory})
    assert len(RunLogReader(tmp_path / "cut.mcap").points()) == 10
    resumed, out = run_procedure(PROC, STAND, registry=reg, out=tmp_path / "resumed.mcap", resume=tmp_path / "cut.mcap")
    assert [measured(p) for p in resumed.points] == [measured(p) for p in full.points]
    assert resumed.analyses == full.analyses
    assert [measured(p) for p in RunLogReader(out).points()] == [measured(p) for p in full.points]


def test_point_record_round_trips_through_json():
    p = PointRecord(3, {"fov": 2, "index": 7, "role": "test"}, {"outer": 1.0}, commanded_deg={"outer": 1.0}, step_path="steps[1]")
    assert PointRecord.from_json(json.loads(json.dumps(p.to_json()))) == p


def test_point_record_written_before_tags_reads_its_fields_as_tags():
    old = {"seq": 3, "fov": 2, "index": 7, "role": "test", "angles_deg": {"outer": 1.0}, "commanded_deg": {}, "step_path": "",
           "t_end_s": 1.5, "state": {}, "frames": {"t_s": [], "counter": [], "spots": []}}
    p = PointRecord.from_json(old)
    assert p.tags == {"fov": 2, "index": 7, "role": "test"} and p.t_end_s == 1.5


def test_drivers_record_raw_bytes_and_events(reg, tmp_path):
    class Talking(CountingStage):
        def __init__(self, settings, ctx):
            super().__init__(settings, ctx)
            self.ctx = ctx

        def move_to(self, targets):
            self.ctx.record_bytes("tx", f"MOVE {targets['outer']:.3f}\n".encode())
            self.ctx.record_bytes("rx", b"OK\n")
            if self.moves == 2:
                self.ctx.record_event("retry", {"attempt": 1})
            return super().move_to(targets)

    _, out = _run(reg, tmp_path, factories={"turntable": Talking})
    log = RunLogReader(out)
    raw = list(log.iter_topic("/transport/turntable/bytes"))
    assert raw[0] == {"dir": "tx", "hex": b"MOVE 30.000\n".hex()} and raw[1]["dir"] == "rx"
    assert list(log.iter_topic("/device/turntable/events")) == [{"kind": "retry", "fields": {"attempt": 1}}]
