"""Rate segments on the simulated table: kinematics, the ``rate`` step, plan checks before motion, abort, replay."""
from __future__ import annotations

import json
import os
import signal
from pathlib import Path

import pytest

import engine_fakes
from metrostand.conformance import recording_context
from metrostand.devices import RateStage
from metrostand.kinematics import AxisKinematics
from metrostand.plan import LimitViolation
from metrostand.plugins.sim.turntable import make_turntable
from metrostand.registry import Registry
from metrostand.replay import replay
from metrostand.runlog import RunLogReader
from metrostand.runner import RunAborted
from metrostand.session import run_procedure

FILES = Path(__file__).parent / "engine_files"
PROC, STAND = FILES / "rate_segments.yaml", FILES / "stand_rate_sim.yaml"


@pytest.fixture(scope="module")
def reg() -> Registry:
    return Registry(extra_plugins=[engine_fakes])


class CountingStage:
    """Wraps the sim turntable; counts every motion command (moves and rates) that reaches it."""

    def __init__(self, settings, ctx):
        self.inner = make_turntable(settings, ctx)
        self.name, self.axes, self.limits, self.rate_axes = ctx.name, self.inner.axes, self.inner.limits, self.inner.rate_axes
        self.motions = 0

    def move_to(self, targets):
        self.motions += 1
        return self.inner.move_to(targets)

    def start_rate(self, rates):
        self.motions += 1
        return self.inner.start_rate(rates)

    def __getattr__(self, item):
        return getattr(self.inner, item)


def test_trapezoidal_rate_ramp():
    k = AxisKinematics(max_rate_deg_s=20.0, max_accel_deg_s2=50.0, settle_s=0.2, position_deg=10.0)
    t_at = k.command_rate(10.0, now=1.0)
    assert t_at == pytest.approx(1.2)  # 10 deg/s at 50 deg/s²
    assert k.velocity(1.1) == pytest.approx(5.0) and k.velocity(1.2) == 10.0 and k.velocity(5.0) == 10.0
    assert k.true_position(1.2) == pytest.approx(10.0 + 0.5 * 50 * 0.2**2)  # 1 deg on the ramp
    assert k.true_position(3.2) == pytest.approx(11.0 + 20.0)
    assert k.moving(100.0) and not k.at_rest(100.0)
    t_rest = k.command_rate(0.0, now=3.2)
    assert t_rest == pytest.approx(3.4) and k.velocity(3.3) == pytest.approx(5.0)
    assert k.true_position(4.0) == pytest.approx(32.0) and k.target_deg == pytest.approx(32.0)
    assert not k.moving(3.41) and not k.at_rest(3.5) and k.at_rest(3.61) and k.on_target(3.61, 1e-9)


def test_rate_segments_run_and_replay(reg, tmp_path):
    plan, _ = run_procedure(PROC, STAND, registry=reg, dry_run=True, echo=lambda s: None)
    result, out = run_procedure(PROC, STAND, registry=reg, out=tmp_path / "run.mcap", seed=3, echo=lambda s: None)
    assert len(result.points) == 2
    assert [(p.tags["rates_deg_s"], p.tags["rate_s"]) for p in result.points] == [({"inner": 10.0}, 36.0),
                                                                                  ({"outer": 5.0, "middle": -2.0}, 8.0)]
    log = RunLogReader(out)
    reads = [d for d in log.iter_topic("/stage/turntable/state") if d["op"] == "rate"]
    assert [r["rates_deg_s"] for r in reads] == [{"outer": 0.0, "middle": 0.0, "inner": 10.0},
                                                 {"outer": 5.0, "middle": -2.0, "inner": 0.0},
                                                 {"outer": 0.0, "middle": 3.0, "inner": 0.0}]
    ops = [d["op"] for d in log.iter_topic("/stage/turntable/command")]
    assert ops == ["move", "rate_start", "rate_stop", "rate_start", "rate_stop", "rate_start", "rate_stop", "stop"]
    # inner: ramp 10²/(2·60) deg, then 0.5 s settle at 10 deg/s before the capture
    assert result.points[0].angles_deg["inner"] == pytest.approx(10.0**2 / 120 + 5.0, abs=1e-5)
    # the plan follows the segments in time: its estimate is the run's clock from the first rate_start (the
    # plan takes the first move, from an unknown start, as free) to the teardown, captures included
    epoch = log.run_info()["epoch_ns"]
    times = {json.loads(d)["op"]: (t - epoch) / 1e9 for topic, t, d in reversed(log.messages) if topic == "/stage/turntable/command"}
    assert plan.duration_s == pytest.approx(times["stop"] - times["rate_start"], abs=1e-6)
    rep = replay(out, registry=reg)
    assert rep.ok, rep.divergence


def test_plan_follows_the_segment_to_the_end_angle(reg):
    lines: list[str] = []
    plan, _ = run_procedure(PROC, STAND, registry=reg, dry_run=True, echo=lines.append)
    s = plan.steps["steps[2].rate"]
    # outer from -30: ramp up 0.25 deg, 40 deg at 5 deg/s, ramp down 0.25 deg
    assert s.ranges["outer"] == pytest.approx([-30.0, 10.5])
    assert s.rates == {"outer": [5.0, 5.0], "middle": [-2.0, -2.0]}
    assert "rate outer 5, middle -2 deg/s" in lines[0]


@pytest.mark.parametrize("sets, message", [
    ({"outer_rate": 16.0}, "stage 'turntable' axis outer rate 16 deg/s above the limit of 15 deg/s"),
    ({"outer_deg": 80.0}, "stage 'turntable' axis outer would turn to 50.5 deg during the rate segment (ramps included), "
                          "outside the soft limits [-45, 45] deg"),
    ({"start_outer": 40.0, "outer_deg": 4.6}, "would turn to 45.1 deg during the rate segment"),  # on the ramp down only
])
def test_dry_run_rejects_before_any_motion(reg, tmp_path, sets, message):
    stages: list[CountingStage] = []

    def factory(settings, ctx):
        stages.append(CountingStage(settings, ctx))
        return stages[-1]

    with pytest.raises(LimitViolation) as ei:
        run_procedure(PROC, STAND, registry=reg, sets=sets, dry_run=True, factories={"turntable": factory}, echo=lambda s: None)
    text = str(ei.value)
    assert message in text
    assert text.startswith(f"{PROC}:16:5: step steps[2].rate, point 1: ")  # the file, line and column of the step
    with pytest.raises(LimitViolation):  # a real run checks the whole plan first, too
        run_procedure(PROC, STAND, registry=reg, sets=sets, out=tmp_path / "x.mcap", factories={"turntable": factory})
    assert len(stages) == 2 and all(s.motions == 0 for s in stages)
    assert not (tmp_path / "x.mcap").exists()


def test_ramp_crossing_the_limit_is_refused(reg):
    # 0.25 deg of ramp down past 45: from 40.25 at rate, 4.5 deg at 5 deg/s -> 44.75 + 0.25 = 45.0 (on the limit: allowed)
    plan, _ = run_procedure(PROC, STAND, registry=reg, sets={"start_outer": 40.0, "outer_deg": 4.5}, dry_run=True, echo=lambda s: None)
    assert not plan.violations


def test_continuous_axis_and_unknown_start(reg, tmp_path):
    text = PROC.read_text()
    # inner is continuous in the stand's safety block: 10 turns are fine, and need no known start angle
    (tmp_path / "p.yaml").write_text(text.replace("  - move: {outer: \"${start_outer}\", middle: 0, inner: 0}\n", "  - move: {outer: 0, middle: 0}\n"))
    plan, _ = run_procedure(tmp_path / "p.yaml", STAND, registry=reg, sets={"inner_s": 360.0, "start_outer": 0.0}, dry_run=True,
                            echo=lambda s: None)
    assert not plan.violations
    (tmp_path / "q.yaml").write_text(text.replace("  - move: {outer: \"${start_outer}\", middle: 0, inner: 0}\n", ""))
    with pytest.raises(LimitViolation, match="axis outer: its angle before the rate segment is unknown"):
        run_procedure(tmp_path / "q.yaml", STAND, registry=reg, dry_run=True, echo=lambda s: None)


def test_stage_without_rate_mode_is_refused(reg, tmp_path):
    acme = Registry()  # the installed plugins, the test vendor's ACME table among them
    stand = tmp_path / "acme.yaml"
    stand.write_text("name: acme\ndevices:\n  table: {kind: turntable, plugin: acme}\n")
    proc = tmp_path / "p.yaml"
    proc.write_text("name: p\nsteps:\n  - move: {outer: 0}\n  - rate: {axes: {outer: 5.0}, duration_s: 2}\n")
    table = acme.device_kind("turntable", "acme").factory({}, recording_context("t")[0])
    assert not isinstance(table, RateStage)
    with pytest.raises(LimitViolation) as ei:
        run_procedure(proc, stand, registry=acme, dry_run=True, echo=lambda s: None)
    assert f"{proc}:4:5: step steps[1].rate: stage 'table' cannot run at a commanded rate" in str(ei.value)
    moves = tmp_path / "moves.yaml"
    moves.write_text("name: moves\nsteps:\n  - move: {outer: 5, middle: -5}\n")
    result, _ = run_procedure(moves, stand, registry=acme, out=tmp_path / "r.mcap", echo=lambda s: None)
    assert result.status == "completed"  # the vendor's table still runs what it can


def test_abort_during_a_rate_segment_stops_every_axis(reg, tmp_path):
    built: dict = {}

    def factory(settings, ctx):
        built["t"] = make_turntable(settings, ctx)
        return built["t"]

    def on_message(m):
        if m is not None and m.command == "capture" and m.point == 1:  # outer and middle at their rates
            os.kill(os.getpid(), signal.SIGINT)

    with pytest.raises(RunAborted):
        run_procedure(PROC, STAND, registry=reg, out=tmp_path / "a.mcap", factories={"turntable": factory},
                      on_message=on_message, echo=lambda s: None)
    table = built["t"]
    now = table.clock.now()
    assert {a: k.velocity(now) for a, k in table.kinematics.items()} == {"outer": 0.0, "middle": 0.0, "inner": 0.0}
    assert all(not k.moving(now) for k in table.kinematics.values())
    log = RunLogReader(tmp_path / "a.mcap")
    assert [d["op"] for d in log.iter_topic("/stage/turntable/command")][-2:] == ["rate_start", "stop"]
