"""The teardown report says which actions succeeded and which failed.

The emulated SCPI table stops answering for good after its 40th request (a dead controller, armed by
schedule in the stand's ``emulator:`` settings): the run ends with a device fault, the teardown cannot
stop the table but does switch the star simulator off, and both the CLI's line and the run log's
``teardown`` event say exactly that; the run log is still closed (readable to its end, every completed
point in it).
"""
import subprocess
import sys
from pathlib import Path

import yaml

from metrostand.runlog import RunLogReader

sys.path.insert(0, str(Path(__file__).parent))
from emulated_grid import GRID, POINTS, STANDS  # noqa: E402


def _stand(tmp_path):
    """emu_serial.yaml whose table dies after its 40th request; its reply timeout cut to 0.2 s (a quicker teardown),
    the other devices' left at 1 s (a loaded host must not fail them first)."""
    data = yaml.safe_load((STANDS / "emu_serial.yaml").read_text())
    table = data["devices"]["turntable"]["settings"]
    table["timeout_s"] = 0.2
    table["emulator"]["faults"] = [{"kind": "no_reply", "count": None, "after": 40}]
    path = tmp_path / "stand.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    proc = tmp_path / "grid.yaml"
    proc.write_text(GRID)
    return proc, path


def test_dead_device_teardown_is_reported_as_failed(tmp_path):
    proc, stand = _stand(tmp_path)
    out = subprocess.run([sys.executable, "-m", "metrostand.cli", "run", str(proc), "--stand", str(stand),
                          "--out", str(tmp_path / "run.mcap"), "--seed", "1", "--no-progress"],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 4, out.stderr
    assert "Traceback" not in out.stderr
    line = out.stderr.strip().splitlines()[-1]
    assert line.startswith("device fault: turntable: ") and "teardown FAILED: turntable not stopped (" in line, line
    assert "axes not halted: outer, middle, inner" in line and "done: star off, run log closed" in line, line
    assert "teardown done" not in out.stderr and "stages stopped" not in out.stderr

    reader = RunLogReader(tmp_path / "run.mcap")
    assert not reader.truncated, reader.error
    points = reader.points()  # how many completed before the 40th request depends on the polling: any prefix
    assert [p.seq for p in points] == list(range(len(points))) and len(points) < POINTS
    events = list(reader.iter_topic("/procedure/events"))
    teardown = events[-1]
    assert teardown["event"] == "teardown" and teardown["status"] == "fault"
    assert teardown["done"] == ["star off"] and len(teardown["failed"]) == 1, teardown
    assert teardown["failed"][0].startswith("turntable not stopped (turntable: axes not halted: outer, middle, inner;")
    assert [e["device"] for e in events if e["event"] == "teardown_error"] == ["turntable"]
