"""A reader that closes ``metrostand``'s standard output early (``metrostand run … | head``) is no device fault:
the rest of the output is dropped, nothing is printed about it, the status is 141 (README, exit statuses) unless
the command ends with another (a device fault keeps its 4), and a run goes on to its end. The reader is a real process that has closed its end of the pipe before metrostand
writes (deterministic: every write finds the pipe closed)."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from metrostand.errors import EXIT_PIPE
from metrostand.runlog import RunLogReader

sys.path.insert(0, str(Path(__file__).parent))
from emulated_grid import grid_files  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def _into_closed_reader(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    """``metrostand ARGS`` with its standard output piped into a reader that has already closed its end."""
    r, w = os.pipe()
    reader = subprocess.Popen([sys.executable, "-c", "import sys; sys.stdin.close()"], stdin=r)
    os.close(r)
    assert reader.wait(30) == 0  # the pipe now has no reader
    try:
        return subprocess.run([sys.executable, "-m", "metrostand.cli", *args], stdout=w, stderr=subprocess.PIPE,
                              text=True, cwd=cwd, timeout=300)
    finally:
        os.close(w)


def test_a_run_piped_into_a_closed_reader_completes_and_exits_quietly(tmp_path):
    run = tmp_path / "imu.mcap"
    out = _into_closed_reader(["run", str(ROOT / "procedures" / "imu_multiposition.yaml"), "--stand",
                               str(ROOT / "procedures" / "stands" / "sim_imu.yaml"), "--out", str(run), "--seed", "1",
                               "--no-progress"], tmp_path)
    assert (out.returncode, out.stderr) == (EXIT_PIPE, "")
    log = RunLogReader(run)
    assert not log.truncated and len(log.points()) == 24
    events = list(log.iter_topic("/procedure/events"))
    assert events[-1]["event"] == "teardown" and events[-1]["status"] == "completed", events[-1]
    assert not [e for e in events if e["event"] == "fault"]
    assert (tmp_path / "imu" / "report.md").read_text().startswith("# IMU multi-position calibration")


def test_any_command_piped_into_a_closed_reader_exits_quietly(tmp_path):
    out = _into_closed_reader(["plugins"], tmp_path)
    assert (out.returncode, out.stderr) == (EXIT_PIPE, "")


@pytest.mark.parametrize("stdout", ["read", "closed"])
def test_a_device_whose_connection_breaks_is_still_a_device_fault(stdout, tmp_path):
    """The emulated SCPI table drops every connection after its 40th request: the driver's reconnects fail and the
    run ends with a device fault (4), the CLI's line naming the lost connection; with its output read, or with
    its reader gone (the fault keeps its status and its line, not 141)."""
    proc, stand = grid_files(tmp_path, "serial", "turntable", [{"kind": "drop_connection", "count": None, "after": 40}],
                             quick=("turntable",))
    args = ["run", str(proc), "--stand", str(stand), "--out", str(tmp_path / "run.mcap"), "--seed", "1", "--no-progress"]
    if stdout == "closed":
        out = _into_closed_reader(args, tmp_path)
    else:
        out = subprocess.run([sys.executable, "-m", "metrostand.cli", *args], capture_output=True, text=True, timeout=120)
        assert out.stdout.startswith("measurement  value")  # the verdict table
    assert out.returncode == 4, out.stderr
    line = out.stderr.strip().splitlines()[-1]
    assert line.startswith("device fault: turntable: ") and "connection lost" in line, line
