"""The multi-FOV calibration over each emulated stand (serial, Modbus, CANopen) gives the simulated stand's calibration.

The emulated stands start their own emulators (``procedures/stands/emu_*.yaml``). Their star sensor hides
the same truth as ``sim_paper_3fov.yaml`` and draws centroid noise from the same (seed, frame counter)
stream, but which counters a capture gets depends on the stream's timing, so the two runs see
independent noise draws of the same law: every parameter must agree within 4 combined σ (32 parameters:
at 3σ about one comparison in twelve would fail by chance alone). The grid is the paper's ±4° with 2°
steps instead of 0.25° (5 frames a point, 75 points): a narrower grid leaves the principal points so
poorly determined (σ 20–50 px) that the linearised σ no longer describes the fit. The full protocol
is timed outside the test suite.
"""
import json
import math
from pathlib import Path

import numpy as np
import pytest

from metrostand.conformance.runs import run_emulated
from metrostand.runlog import RunLogReader
from metrostand.session import run_procedure

ROOT = Path(__file__).resolve().parents[1]
PROCEDURE = ROOT / "procedures" / "multi_fov_calibration.yaml"
STANDS = ROOT / "procedures" / "stands"
SMALL = {"half_width_deg": 4.0, "step_deg": 2.0, "frames": 5, "settle_s": 0.025}
SEED = 11
Z_MAX = 4.0
GRID_ONLY = """name: grid_only
parameters:
  fovs: {type: list, default: [1, 2, 3]}
steps:
  - light: {on: true, level: 1.0}
  - loop:
      over: fovs
      as: fov
      steps:
        - select_fov: {fov: "${fov}"}
        - grid: {half_width_deg: 0.5, step_deg: 0.5, frames: 3, settle_s: 0.0, test_every: 0}
  - light: {on: false}
"""


def parameters(doc):
    """{name: (value, sigma)} of a multifov-calibration/1 document (alpha, beta, fovs.<id>.<name>)."""
    out = {}
    for key, v in doc["parameters"].items():
        if key == "fovs":
            out.update({f"fov{fid}.{name}": (p["value"], p["sigma"]) for fid, ps in v.items() for name, p in ps.items()
                        if isinstance(p, dict) and "value" in p})
        elif isinstance(v, dict) and "value" in v:
            out[key] = (v["value"], v["sigma"])
    return out


@pytest.fixture(scope="module")
def sim_calibration(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim") / "run.mcap"
    result, _ = run_procedure(PROCEDURE, STANDS / "sim_paper_3fov.yaml", out=out, sets=SMALL, seed=SEED, echo=lambda s: None)
    return result.analyses["multifov_calibration"]


@pytest.mark.parametrize("stand", ["serial", "modbus", "canopen"])
def test_emulated_stand_calibrates_like_the_simulated_one(stand, sim_calibration, tmp_path):
    run = run_emulated(PROCEDURE, STANDS / f"emu_{stand}.yaml", tmp_path / "run.mcap", sets=SMALL, seed=SEED)
    assert run.error is None, run.error
    assert len(run.result.points) == 75
    emu, sim = parameters(run.result.analyses["multifov_calibration"]), parameters(sim_calibration)
    assert emu.keys() == sim.keys() and len(sim) == 32
    z = {k: abs(emu[k][0] - sim[k][0]) / math.hypot(emu[k][1], sim[k][1]) for k in sim}
    worst = max(z, key=z.get)
    assert z[worst] <= Z_MAX, f"{worst}: emulated {emu[worst]}, simulated {sim[worst]} (value, sigma): {z[worst]:.2f} combined sigma"
    reader = RunLogReader(tmp_path / "run.mcap")
    for device in ("turntable", "star", "sensor"):  # every driver's raw bytes are in the run log
        assert any(True for _ in reader.iter_topic(f"/transport/{device}/bytes")), device
    assert not reader.truncated


def test_emulated_sensor_noise_is_the_seeded_counter_stream(tmp_path):
    """Every recorded frame's centroids are the model's at the commanded angles plus the noise of (seed, frame counter)."""
    import yaml

    from metrostand.plugins.multifov.spots import frames_of
    from metrostand.plugins.telemetry_sensor.scene import multifov_scene

    procedure = tmp_path / "grid.yaml"
    procedure.write_text(GRID_ONLY)
    run = run_emulated(procedure, STANDS / "emu_serial.yaml", tmp_path / "run.mcap", sets={"fovs": [2]}, seed=SEED)
    assert run.error is None, run.error
    stand = yaml.safe_load((STANDS / "emu_serial.yaml").read_text())
    angles = {}
    scene = multifov_scene(stand["devices"]["sensor"]["settings"]["emulator"], lambda: angles, SEED)
    checked = 0
    reader = RunLogReader(tmp_path / "run.mcap")
    for topic, _, data in reader.messages:
        if topic == "/stage/turntable/command" and json.loads(data)["op"] == "move":
            angles.update({a: float(f"{t:.6f}") for a, t in json.loads(data)["targets"].items()})  # the SCPI demand has 6 decimals
        elif topic == "/sensor/sensor/readings":
            for fr in frames_of(reader.readings(topic, data)[2]):
                want = {s.fov: (s.u_px, s.v_px) for s in scene(fr.t_s, fr.counter)}
                got = {s.fov: (s.u_px, s.v_px) for s in fr.spots}
                assert got.keys() == want.keys() == {2}
                assert np.allclose(got[2], want[2], rtol=0, atol=1e-9), (fr.counter, got, want)
                checked += 1
    assert checked == 9 * 3


def test_hardware_run_log_is_synced_to_disk_after_every_point(tmp_path, fsyncs):
    """On the wall clock (real or emulated hardware) a power cut keeps every completed point."""
    procedure = tmp_path / "grid.yaml"
    procedure.write_text(GRID_ONLY)
    run = run_emulated(procedure, STANDS / "emu_serial.yaml", tmp_path / "run.mcap", sets={"fovs": [2]}, seed=SEED)
    assert run.error is None, run.error
    assert len(run.result.points) == 9 and len(fsyncs) >= 9 + 1  # every point, and the close
