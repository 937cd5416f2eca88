"""Rate segments through the engine on the emulated hardware turntables (each started in-process by its stand).

Every check reads the emulator's own state (its table: commanded rates, motion requests, true rates), not the
driver's: rates read back within the emulator's stated accuracy, a plan violation sends no motion command at
all, an abort during a rate segment leaves every axis at rest. The runs replay with no divergence.
"""
from __future__ import annotations

import json
import os
import re
import signal
import time

import pytest

from metrostand.conformance.runs import run_emulated
from metrostand.plan import LimitViolation
from metrostand.replay import replay
from metrostand.runlog import RunLogReader
from metrostand.runner import RunAborted
from metrostand.session import run_procedure
from metrostand.validation import ValidationFailed

NOISE = 0.002  # deg/s: the emulators' rate noise in these runs
CONNECTION = {
    "scpi": {},
    "modbus": {"transport": "tcp"},  # the documented example map, with its rate block
    "canopen": {"interface": "virtual", "counts_per_deg": 100000},
}
STAND = """name: emu_rate_{plugin}
devices:
  turntable:
    kind: turntable
    plugin: {plugin}
    settings:{extra}
      limits:
        outer: {{min_deg: -90, max_deg: 90, max_rate_deg_s: 20, max_accel_deg_s2: 50}}
        middle: {{min_deg: -90, max_deg: 90, max_rate_deg_s: 20, max_accel_deg_s2: 50}}
        inner: {{min_deg: -360, max_deg: 360, max_rate_deg_s: 30, max_accel_deg_s2: 60}}
      timeout_s: 1.0
      poll_s: 0.002
      stall_s: 0.5
      emulator: {{speed: 20, settle_s: 0.05, rate_noise_deg_s: {noise}}}
safety:
  turntable:
    outer: {{min_deg: -45, max_deg: 45}}
    middle: {{min_deg: -90, max_deg: 90}}
    inner: {{continuous: true}}
"""
PROCEDURE = """name: rates_each_axis
parameters:
  outer_rate: {type: float, default: 5.0}
  outer_s: {type: float, default: 2.0}
steps:
  - move: {outer: 0, middle: 0, inner: 0}
  - rate: {axes: {inner: 12.0}, duration_s: 2}
  - rate: {axes: {outer: "${outer_rate}", middle: -4.0, inner: -8.0}, duration_s: "${outer_s}"}
  - rate: {axes: {middle: 6.0}, angle_deg: 12}
"""
COMMANDED = [{"inner": 12.0}, {"outer": 5.0, "middle": -4.0, "inner": -8.0}, {"middle": 6.0}]


@pytest.fixture(params=sorted(CONNECTION))
def files(request, tmp_path):
    stand = tmp_path / "stand.yaml"
    extra = "".join(f"\n      {k}: {v}" for k, v in CONNECTION[request.param].items())
    stand.write_text(STAND.format(plugin=request.param, noise=NOISE, extra=extra))
    proc = tmp_path / "proc.yaml"
    proc.write_text(PROCEDURE)
    return proc, stand


def _table(run):
    return run.emulator("turntable").table


def test_rates_on_every_axis_read_back_within_the_stated_accuracy(files, tmp_path):
    proc, stand = files
    run = run_emulated(proc, stand, tmp_path / "run.mcap")
    assert run.error is None, run.error
    emu = run.emulator("turntable")
    accuracy = emu.rate_accuracy_deg_s
    assert NOISE <= accuracy < NOISE + 1e-3
    log = RunLogReader(run.path)
    reads = [d["rates_deg_s"] for d in log.iter_topic("/stage/turntable/state") if d["op"] == "rate"]
    assert len(reads) == len(COMMANDED)
    for want, got in zip(COMMANDED, reads):
        for axis in ("outer", "middle", "inner"):
            assert abs(got[axis] - want.get(axis, 0.0)) <= accuracy, f"{axis}: {got[axis]} deg/s read, {want.get(axis, 0.0)} commanded"
    table = _table(run)
    assert [r for r in table.motion_requests if r[0] == "rate" and r[2] != 0.0] == [
        ("rate", a, r) for seg in COMMANDED for a, r in seg.items()]
    assert table.still()
    rep = replay(run.path)
    assert rep.ok, rep.divergence


@pytest.mark.parametrize("sets, message", [
    ({"outer_rate": 25.0}, "stage 'turntable' axis outer rate 25 deg/s above the limit of 20 deg/s"),
    # 5 deg/s for 10 s, the ramps (0.25 deg each) and 5 deg/s while the inner axis' ramp to 8 deg/s ends
    ({"outer_s": 10.0}, r"stage 'turntable' axis outer would turn to 50\.[5-9]\d* deg during the rate segment"),
])
def test_limits_refuse_the_run_before_any_motion_command(files, tmp_path, sets, message):
    proc, stand = files
    with pytest.raises(LimitViolation, match=message):  # the dry run (no device is built for a hardware stand)
        run_procedure(proc, stand, sets=sets, dry_run=True, echo=lambda s: None)
    run = run_emulated(proc, stand, tmp_path / "run.mcap", sets=sets)
    assert isinstance(run.error, LimitViolation) and re.search(message, str(run.error))
    table = _table(run)
    assert table.motion_requests == [] and table.stop_requests == []


def test_dry_run_refuses_a_ramp_above_the_safety_acceleration(files, tmp_path):
    proc, stand = files
    stand.write_text(stand.read_text().replace("outer: {min_deg: -45, max_deg: 45}", "outer: {min_deg: -45, max_deg: 45, max_accel_deg_s2: 40}"))
    with pytest.raises(ValidationFailed, match=r"stand.yaml:\d+:\d+: safety.turntable.outer.max_accel_deg_s2: stage 'turntable' "
                                               r"axis outer is configured for 50 deg/s², above this safety limit of 40 deg/s²"):
        run_procedure(proc, stand, dry_run=True, echo=lambda s: None)


def test_abort_during_a_rate_segment_leaves_every_axis_stopped(files, tmp_path):
    proc, stand = files

    def ctrl_c(m):
        if m is not None and m.command == "rate_hold" and m.step_path == "steps[2].rate":
            os.kill(os.getpid(), signal.SIGINT)  # the operator, while all three axes spin

    run = run_emulated(proc, stand, tmp_path / "run.mcap", on_message=ctrl_c)
    assert isinstance(run.error, RunAborted)
    table = _table(run)
    assert table.commanded_rates() == {"outer": 0.0, "middle": 0.0, "inner": 0.0}  # the teardown stopped each one
    deadline = time.monotonic() + 5.0
    while not table.still() and time.monotonic() < deadline:  # on their ramps down (0.3 s emulated at most)
        time.sleep(0.01)
    assert table.still()
    now = table.now()
    assert {a: k.velocity(now) for a, k in table.axes.items()} == {"outer": 0.0, "middle": 0.0, "inner": 0.0}
    log = RunLogReader(run.path)
    assert [json.loads(d)["op"] for t, _, d in log.messages if t == "/stage/turntable/command"][-1] == "stop"
