"""Persistent faults in a whole run over the emulated stands: a clean abort, then ``--resume`` finishes the run.

Each fault is armed on command in the device's emulator as point 4 begins, on a copy of the
repository's stand file (a device that stops answering has its reply timeout cut to 0.2 s, so that its
attempts and the teardown's run out quicker); the resumed run uses that same file, as ``--resume`` requires. The run must stop
with a DeviceError naming the device (an EMCY is armed to arrive during the point's move: one that
arrives while the table rests is reset, logged, by the next move); on the emulator side every axis was asked to stop and stands
still, and the star simulator is off; the run log is closed and holds every completed point; a resumed
run then completes all points.
"""
import subprocess
import sys
from pathlib import Path

import pytest

from metrostand.conformance.runs import run_emulated
from metrostand.runlog import RunLogReader

sys.path.insert(0, str(Path(__file__).parent))
from emulated_grid import FRAMES, POINTS, grid_files  # noqa: E402

AT = 4
CASES = [  # stand, device, fault kind, inject params, what the error says
    ("serial", "turntable", "no_reply", {"count": None}, "failed after 3 attempts"),
    ("serial", "turntable", "protocol_error", {}, "instrument error -310"),
    ("serial", "turntable", "stuck_axis", {"axis": "outer"}, "stuck"),
    ("serial", "turntable", "interlock", {}, "interlock open"),
    ("serial", "sensor", "no_reply", {"count": None}, "receive telemetry failed"),
    ("modbus", "turntable", "no_reply", {"count": None}, "failed after 3 attempts"),
    ("modbus", "turntable", "protocol_error", {}, "Modbus exception 4"),
    ("modbus", "turntable", "stuck_axis", {"axis": "outer"}, "stuck"),
    ("modbus", "turntable", "interlock", {}, "interlock open"),
    ("canopen", "turntable", "no_reply", {"count": None}, "failed after 3 attempts"),
    ("canopen", "turntable", "protocol_error", {}, "SDO abort 0x08000020"),
    ("canopen", "turntable", "protocol_error", {"emcy": True, "after": 3}, "EMCY 0x8611"),  # during the point's move
    ("canopen", "turntable", "stuck_axis", {"axis": "outer"}, "stuck"),
    ("canopen", "turntable", "interlock", {}, "interlock open"),
]


def _inject(device, kind, params):
    params = dict(params)
    count = params.pop("count", 1)

    def action(devices):
        emu = devices[device].emulator
        (emu.table.faults if hasattr(emu, "table") else emu.faults).inject(kind, count, **params)
    return action


def faulted_run(tmp_path, stand, device, kind, params):
    proc, path = grid_files(tmp_path, stand, quick=(device,) if kind == "no_reply" else ())
    run = run_emulated(proc, path, tmp_path / "run.mcap", at_point={AT: _inject(device, kind, params)})
    return proc, path, run


@pytest.mark.parametrize("stand,device,kind,params,says", CASES, ids=[f"{c[0]}-{c[1]}-{c[2]}{'-emcy' if 'emcy' in c[3] else ''}" for c in CASES])
def test_persistent_fault_aborts_cleanly_and_resume_finishes(stand, device, kind, params, says, tmp_path):
    proc, stand_file, run = faulted_run(tmp_path, stand, device, kind, params)
    assert run.fired == [AT]
    assert run.error is not None, "the run did not fail"
    assert run.error.device == device and says in str(run.error), str(run.error)
    table = run.emulator("turntable").table
    assert set(table.stop_requests) == {"outer", "middle", "inner"}, table.stop_requests  # the teardown's stop arrived
    assert table.still()
    assert run.emulator("star").on is False
    reader = RunLogReader(run.path)
    assert not reader.truncated, reader.error
    done = reader.points()
    assert [p.seq for p in done] == list(range(len(done)))
    assert AT <= len(done) < POINTS if kind == "stuck_axis" else len(done) == AT
    assert all(len(p.samples("spots")) == FRAMES for p in done)
    events = [e["event"] for e in reader.iter_topic("/procedure/events")]
    assert "fault" in events and events[-1] == "teardown"

    resumed = run_emulated(proc, stand_file, tmp_path / "resumed.mcap", resume=run.path)
    assert resumed.error is None, resumed.error
    points = RunLogReader(tmp_path / "resumed.mcap").points()
    assert [p.seq for p in points] == list(range(POINTS))
    assert [p.angles_deg for p in points[: len(done)]] == [p.angles_deg for p in done]


def test_cli_resume_finishes_a_faulted_run(tmp_path):
    """``metrostand run ... --resume RUN.mcap`` on the run an interlock trip aborted."""
    proc, stand_file, run = faulted_run(tmp_path, "serial", "turntable", "interlock", {})
    assert run.error is not None
    out = subprocess.run([sys.executable, "-m", "metrostand.cli", "run", str(proc), "--stand", str(stand_file),
                          "--resume", str(run.path), "--out", str(tmp_path / "cli.mcap"), "--no-progress"],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert f"({POINTS} points)" in out.stdout
    assert len(RunLogReader(tmp_path / "cli.mcap").points()) == POINTS
