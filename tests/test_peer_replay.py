"""A sensor that reads its stage inside ``capture`` (``ctx.peer``, docs/adding-a-sensor-type.md) on a turntable whose
replay is byte-level (``replayed_line``): the run logs the sensor's reads as its own, the replay makes them again
in their place, so the real driver re-reads every recorded byte in order, and an altered reply to one of them
diverges there.

The example inclinometer (tests/inclinometer_plugin) on the emulated SCPI table (socket://, real emulator).
"""
from __future__ import annotations

import importlib.metadata as md
import json
from pathlib import Path

import pytest

from metrostand.registry import Registry
from metrostand.replay import replay
from metrostand.runlog import RunLog, RunLogReader, copy_header
from metrostand.session import run_procedure
from plugin_packages import entry_point

HERE = Path(__file__).parent
PLUGIN = HERE / "inclinometer_plugin"


@pytest.fixture(scope="module")
def reg() -> Registry:
    scpi = next(ep for ep in md.entry_points(group="metrostand") if ep.name == "scpi_turntable")
    return Registry(entry_points=[scpi, entry_point("inclino", "metrostand_inclino", "inclinometer_plugin")])


@pytest.fixture(scope="module")
def recorded(reg, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("peer") / "run.mcap"
    result, path = run_procedure(PLUGIN / "procedure.yaml", PLUGIN / "stand_scpi.yaml", registry=reg, out=out, seed=5,
                                 sets=["samples=5"], echo=lambda s: None)
    assert len(result.points) == 7
    return path


def _sent(reader: RunLogReader) -> list[str]:
    return [d["hex"] for d in reader.iter_topic("/transport/table/bytes") if d["dir"] == "tx"]


def test_a_sensor_reading_its_stage_replays_through_the_byte_level_driver(reg, recorded, tmp_path):
    reader = RunLogReader(recorded)
    states = list(reader.iter_topic("/stage/table/state"))
    peer = [d for d in states if d.get("by")]
    # one read per capture, by the inclinometer, at the capture's step and point, after the engine's own read
    assert [(d["op"], d["by"], d["point"]) for d in peer] == [("position", "inclinometer", p) for p in range(7)]
    engine = {d["point"]: d["angles_deg"] for d in states if not d.get("by")}
    assert all(d["angles_deg"].keys() == engine[d["point"]].keys() for d in peer)

    rep = replay(recorded, registry=reg, out=tmp_path / "replay.mcap")
    assert rep.divergence is None and rep.analysis_diffs == [] and rep.verdict_diffs == [] and rep.points == 7, rep
    again = RunLogReader(tmp_path / "replay.mcap")
    assert _sent(again) == _sent(reader)  # the driver wrote every request again, the sensor's reads' included
    assert [d for d in again.iter_topic("/stage/table/state") if d.get("by")] == peer


def test_an_altered_reply_to_the_sensors_read_diverges_there(reg, recorded, tmp_path):
    reader = RunLogReader(recorded)
    # the inclinometer's read at point 6 is logged after its bytes, the replies to it (outer, middle, inner)
    at = next(i for i, (t, _, d) in enumerate(reader.messages) if t == "/stage/table/state" and json.loads(d).get("by")
              and json.loads(d)["point"] == 6)
    # (the serial reads arrive in chunks the scheduler decides: alter the last chunk before it that holds a separator)
    rx = [i for i, (t, _, d) in enumerate(reader.messages[:at]) if t == "/transport/table/bytes" and json.loads(d)["dir"] == "rx"
          and b";" in bytes.fromhex(json.loads(d)["hex"])]
    target = rx[-1]
    log = RunLog(tmp_path / "altered.mcap", epoch_ns=reader.run_info()["epoch_ns"])
    copy_header(reader, log)
    for i, (t, ns, data) in enumerate(reader.messages):
        if i == target:
            data = json.dumps({"dir": "rx", "hex": bytes.fromhex(json.loads(data)["hex"]).replace(b";", b"1;", 1).hex()}).encode()
        log.write_raw(t, data, ns)
    log.close()
    rep = replay(tmp_path / "altered.mcap", registry=reg, out=tmp_path / "replay.mcap")
    assert rep.divergence and "point 6 (in a stage read by inclinometer)" in rep.divergence, rep.divergence
    assert "parsed the position differently" in rep.divergence
