"""The example sensor plugin (tests/inclinometer_plugin, docs/adding-a-sensor-type.md) on an unchanged core.

A single-axis inclinometer on the simulated turntable, registered through its package's entry point:
it runs a procedure, logs its readings to MCAP, replays without divergence (core's generic replay
sensor, from the recorded description), shows in the live view and feeds its analysis.
"""
from __future__ import annotations

import importlib.metadata as md
import json
from pathlib import Path

import pytest

from metrostand.registry import Registry
from plugin_packages import entry_point
from metrostand.replay import replay
from metrostand.runlog import RunLogReader
from metrostand.session import results_dir, run_procedure

HERE = Path(__file__).parent
PLUGIN = HERE / "inclinometer_plugin"
CORE = HERE.parent / "core"


@pytest.fixture(scope="module")
def reg() -> Registry:
    sim = next(ep for ep in md.entry_points(group="metrostand") if ep.name == "sim")
    return Registry(entry_points=[sim, entry_point("inclino", "metrostand_inclino", "inclinometer_plugin")])


def test_inclinometer_runs_logs_replays_and_calibrates(reg, tmp_path):
    result, out = run_procedure(PLUGIN / "procedure.yaml", PLUGIN / "stand.yaml", registry=reg, out=tmp_path / "run.mcap",
                                seed=5, echo=lambda s: None)
    assert len(result.points) == 7 and result.points[2].tags == {"segment": "sweep", "index": 2, "role": "test"}
    doc = result.analyses["inclino_calibration"]
    # the stand's truth: bias 0.12 deg, scale 3e-3, noise 0.002 deg over 5 x 50 cal samples
    assert doc["bias_deg"] == pytest.approx(0.12, abs=5e-4) and doc["scale"] == pytest.approx(3e-3, abs=3e-5)
    assert doc["cal_rms_deg"] == pytest.approx(0.002, rel=0.2) and doc["vs_nominal"]["bias_deg"] == doc["bias_deg"]
    csv = (results_dir(out) / "inclino.csv").read_text().splitlines()
    assert csv[0] == "point,role,t_s,outer_deg,tilt_deg" and len(csv) == 1 + 7 * 50

    reader = RunLogReader(out)
    captures = [reader.readings(t, d) for t, _, d in reader.messages if t == "/sensor/inclinometer/readings"]
    head, channels, readings = captures[0]
    assert [(c.name, c.unit, c.dtype) for c in channels] == [("tilt", "deg", "<f8"), ("temperature", "degC", "<f4")]
    assert len(captures) == 7 and readings[0].values["tilt"].shape == (50,)
    logged = [p.samples("tilt") for p in reader.points()]
    assert all((a == p.samples("tilt")).all() for a, p in zip(logged, result.points, strict=True))
    assert json.loads(json.dumps(doc)) == next(reader.iter_topic("/analysis/inclino_calibration"))

    rep = replay(out, registry=reg, out=tmp_path / "replay.mcap")
    assert rep.divergence is None and rep.analysis_diffs == [] and rep.points == 7


def test_inclinometer_shows_in_the_live_view(reg, tmp_path):
    pytest.importorskip("rerun")
    from rerun.chunk import RrdReader

    from metrostand.liveview import LiveView

    live = LiveView("memory")
    run_procedure(PLUGIN / "procedure.yaml", PLUGIN / "stand.yaml", registry=reg, out=tmp_path / "run.mcap", seed=5,
                  sets={"samples": 5}, live=live, echo=lambda s: None)
    live.close()
    rrd = tmp_path / "live.rrd"
    rrd.write_bytes(live.memory.drain_as_bytes())
    entities = {chunk.entity_path for chunk in RrdReader(str(rrd)).stream()}
    assert {"/sensor/inclinometer/tilt", "/sensor/inclinometer/temperature", "/stage/reported/outer"} <= entities


def test_no_file_in_core_names_the_example_plugin():
    names = ("inclin", "sim_inclino", "tilt_sweep")
    hits = [str(p) for p in CORE.rglob("*") if p.is_file() and p.suffix in (".py", ".json", ".yaml", ".md")
            and any(n in p.read_text(encoding="utf-8", errors="replace").lower() for n in names)]
    assert hits == []
