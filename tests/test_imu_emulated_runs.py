"""The IMU procedures on the emulated IMU stand (emu_imu_modbus.yaml: a real pymodbus rate table and the IMU's
frame stream on a pty, both emulated in-process) against the simulated stand (sim_imu.yaml, the same hidden IMU):
the runs complete, replay from their recorded bytes with no divergence, give readings of the simulated IMU's form,
and calibrate to the simulated run's parameters within 4 combined σ (issue 12, must-show 4)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from metrostand.conformance.runs import run_emulated
from metrostand.replay import replay
from metrostand.runlog import RunLogReader
from metrostand.session import run_procedure

REPO = Path(__file__).resolve().parents[1]
EMU, SIM = REPO / "procedures" / "stands" / "emu_imu_modbus.yaml", REPO / "procedures" / "stands" / "sim_imu.yaml"
PROCEDURES = {"multiposition": (REPO / "procedures" / "imu_multiposition.yaml", ["record_s=0.5", "settle_s=0.2"]),
              "rate": (REPO / "procedures" / "imu_rate.yaml", ["record_s=0.5", "static_s=0.5", "settle_s=0.2"])}


@pytest.fixture(scope="module", params=sorted(PROCEDURES))
def runs(request, tmp_path_factory):
    proc, sets = PROCEDURES[request.param]
    d = tmp_path_factory.mktemp(f"imu_{request.param}")
    emu = run_emulated(proc, EMU, d / "emu.mcap", sets=sets, seed=3)
    assert emu.error is None, emu.error
    sim, _ = run_procedure(proc, SIM, out=d / "sim.mcap", sets=sets, seed=3, echo=lambda s: None)
    return request.param, emu, sim


def test_emulated_readings_have_the_simulated_imus_form(runs):
    name, emu, sim = runs
    emu_points, sim_points = RunLogReader(emu.path).points(), sim.points
    assert len(emu_points) == len(sim_points) > 0
    for e, s in zip(emu_points, sim_points):
        (re_,), (rs,) = e.readings, s.readings
        assert re_.counter.tolist() == rs.counter.tolist()  # numbered by the sample's place in the run, as simulated
        assert np.allclose(np.diff(re_.t_s), 1 / 200, atol=2e-6)  # 200 Hz on the stand clock
        assert set(re_.values) == {"acc", "gyr", "table_deg"} and set(rs.values) == {"acc", "gyr"}
        assert np.allclose(re_.values["gyr"].mean(axis=0), rs.values["gyr"].mean(axis=0), atol=1e-3)  # the same rates (rad/s)
        if "rates_deg_s" not in e.tags:  # the same orientation (m/s²; during a rate segment the phase differs)
            assert np.allclose(re_.values["acc"].mean(axis=0), rs.values["acc"].mean(axis=0), atol=2e-3)
    imu = emu.devices["imu"]
    assert imu.counters["dropped"] == imu.counters["corrupted"] == 0


def test_emulated_run_replays_without_divergence(runs):
    rep = replay(runs[1].path)
    assert rep.ok, rep.divergence


def test_emulated_calibration_agrees_with_the_simulated_one_within_4_combined_sigma(runs):
    name, emu, sim = runs
    a, b = emu.result.analyses["imu_calibration"], sim.analyses["imu_calibration"]
    free = [k for k, v in b["parameters"].items() if not v["fixed"]]
    assert len(free) == (24 if name == "rate" else 15)  # statics alone leave the gyro scales and misalignments held
    assert [k for k, v in a["parameters"].items() if not v["fixed"]] == free
    z = {k: (a["parameters"][k]["value"] - b["parameters"][k]["value"])
         / np.hypot(a["parameters"][k]["sigma"], b["parameters"][k]["sigma"]) for k in free}
    assert max(abs(v) for v in z.values()) < 4.0, z


def test_stream_faults_during_an_emulated_run_are_logged_and_the_run_replays(tmp_path):
    """Frames dropped, corrupted and delayed inside three points' captures (armed from each capture's numbering
    request): the run completes, the run log names every loss, the lost samples are gaps (never filled), and the run
    replays from its bytes with no divergence."""
    def arm(kind, count, **params):
        return lambda devices: devices["imu"].emulator.faults.inject_on_request(kind, count, after=20, **params)

    proc, sets = PROCEDURES["multiposition"]
    run = run_emulated(proc, EMU, tmp_path / "faults.mcap", sets=sets + ["set=faces6"], seed=5,
                       at_point={1: arm("no_reply", 3), 3: arm("corrupt", 1), 4: arm("delayed_reply", 1, delay_s=1.5)})
    assert run.error is None, run.error
    log = RunLogReader(run.path)
    events = [d for d in log.iter_topic("/device/imu/events")]
    count = {k: sum(e["fields"]["count"] for e in events if e["kind"] == k) for k in ("dropped_frames", "corrupted_frames")}
    assert count == {"dropped_frames": 4, "corrupted_frames": 1}  # the corrupted frame's gap counts as dropped too
    assert any(e["kind"] == "retry" for e in events)  # the 1.5 s delay outlasts the 1 s read timeout
    gaps = {p.seq: int(np.sum(np.diff(p.readings[0].counter) - 1)) for p in log.points()}
    assert gaps == {0: 0, 1: 3, 2: 0, 3: 1, 4: 0, 5: 0}
    delayed = log.points()[4].readings[0]
    assert np.allclose(np.diff(delayed.t_s), 1 / 200, atol=2e-6)  # late, not lost, on their own times
    rep = replay(run.path)
    assert rep.ok, rep.divergence
