"""``metrostand replay`` of emulated runs: each driver re-parses its recorded raw bytes, with no divergence.

The hardware plugins register replay factories (``metrostand_replay_factories``): the SCPI table
and the star simulator run on a scripted port built from their recorded bytes, the Modbus table on a
pymodbus client whose wire is the recorded frames, the CANopen table on a canopen network fed the
recorded CAN frames, the telemetry sensor's frame parser on the recorded stream. A recording whose
bytes were altered makes the replay diverge at the step and point where the driver parses them.
"""
import json
import subprocess
import sys
from pathlib import Path

import pytest

from metrostand.replay import replay
from metrostand.runlog import RunLog, RunLogReader, copy_header

ROOT = Path(__file__).resolve().parents[1]
PROCEDURE = ROOT / "procedures" / "multi_fov_calibration.yaml"
SETS = ["half_width_deg=1.0", "step_deg=0.5", "frames=3", "settle_s=0.0"]


def cli(*args):
    return subprocess.run([sys.executable, "-m", "metrostand.cli", *map(str, args)], capture_output=True, text=True, timeout=300)


def record(tmp_path, stand):
    out = tmp_path / "run.mcap"
    sets = [a for s in SETS for a in ("--set", s)]
    run = cli("run", PROCEDURE, "--stand", ROOT / "procedures" / "stands" / f"emu_{stand}.yaml", "--out", out, "--seed", 5,
              "--no-progress", *sets)
    # 3: the calibration fails its own checks (README): with settle_s=0 on a stand in wall time a frame may catch the
    # table still settling, an outlier the run now names; the replay reproduces the run either way
    assert run.returncode in (0, 3), run.stderr
    return out


@pytest.mark.parametrize("stand", ["serial", "modbus", "canopen"])
def test_emulated_run_replays_through_the_drivers(stand, tmp_path):
    out = record(tmp_path, stand)
    reader = RunLogReader(out)
    for device in ("turntable", "star", "sensor"):
        assert sum(1 for _ in reader.iter_topic(f"/transport/{device}/bytes")) > 0, device
    rep = cli("replay", out, "--out", tmp_path / "replay.mcap")
    assert rep.returncode == 0, rep.stderr[-3000:]
    assert "same commands, same analysis results" in rep.stdout
    # the replay's own log holds the bytes the drivers wrote again: the same requests as the run's
    again = RunLogReader(tmp_path / "replay.mcap")
    sent = lambda r: [d["hex"] for d in r.iter_topic("/transport/turntable/bytes") if d["dir"] == "tx"]  # noqa: E731
    assert sent(again) == sent(reader)


def _altered(src, dst, topic, nth, edit):
    """A copy of run log ``src`` whose ``nth`` rx record on ``topic`` is ``edit(bytes)``."""
    reader = RunLogReader(src)
    log = RunLog(dst, epoch_ns=reader.run_info()["epoch_ns"])
    copy_header(reader, log)
    k = 0
    for t, ns, data in reader.messages:
        if t == topic and json.loads(data)["dir"] == "rx":
            if k == nth:
                data = json.dumps({"dir": "rx", "hex": edit(bytes.fromhex(json.loads(data)["hex"])).hex()}).encode()
            k += 1
        log.write_raw(t, data, ns)
    log.close()


def test_altered_bytes_diverge_where_the_driver_parses_them(tmp_path):
    out = record(tmp_path, "serial")
    replies = [bytes.fromhex(d["hex"]) for d in RunLogReader(out).iter_topic("/transport/turntable/bytes") if d["dir"] == "rx"]
    # the table's last "position;status;stb" reply: the angle read for the last point's capture; one digit more
    nth = max(i for i, r in enumerate(replies) if r.count(b";") == 2)
    _altered(out, tmp_path / "altered.mcap", "/transport/turntable/bytes", nth, lambda b: b.replace(b";", b"1;", 1))
    rep = replay(tmp_path / "altered.mcap", out=tmp_path / "replay.mcap")
    assert rep.divergence and "turntable" in rep.divergence and "position" in rep.divergence, rep.divergence
    assert "point 74" in rep.divergence
