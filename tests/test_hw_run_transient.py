"""Transient faults in a whole run over the emulated stands: retried, logged as device events, nothing lost.

Each fault (no reply once, a delayed reply, a corrupted frame, one dropped connection) is armed by
schedule in the ``emulator:`` settings of a copy of the stand file (turntables, star simulator) or, for the sensor's
free-running stream, on command from the request by which a capture asks the sensor to number its frames (so that
it hits the capture).
The run must finish with every point and every frame in the MCAP log, and the recording must replay
through the drivers without divergence (a late reply arrives late again).
"""
import pytest

from emulated_grid import FRAMES, POINTS, TIMEOUT_S, grid_files
from metrostand.conformance.runs import run_emulated
from metrostand.replay import replay
from metrostand.plugins.multifov.spots import frames_of
from metrostand.runlog import RunLogReader

TRANSIENT = ["no_reply", "delayed_reply", "corrupt", "drop_connection"]


def _params(kind):
    return {"delay_s": 1.75 * TIMEOUT_S} if kind == "delayed_reply" else {}


def assert_complete(run, device, kind):
    assert run.error is None, run.error
    reader = RunLogReader(run.path)
    assert not reader.truncated
    points = reader.points()
    assert [p.seq for p in points] == list(range(POINTS))
    for p in points:
        frames = frames_of(p.readings)
        assert len(frames) == FRAMES and all(any(s.fov == 1 for s in f.spots) for f in frames), p.seq
        assert set(p.angles_deg) == {"outer", "middle", "inner"}
    assert [k for k, _ in run.faults(device).log] == [kind], "the fault did not fire exactly once"
    rep = replay(run.path)
    assert rep.divergence is None and rep.analysis_diffs == [] and rep.points == POINTS, rep
    events = [e["kind"] for e in reader.iter_topic(f"/device/{device}/events")]
    return events


@pytest.mark.parametrize("kind", TRANSIENT)
@pytest.mark.parametrize("stand", ["serial", "modbus", "modbus_rtu", "canopen"])
def test_turntable_transient_fault_is_retried(stand, kind, tmp_path):
    proc, path = grid_files(tmp_path, stand, "turntable", [{"kind": kind, "after": 40, **_params(kind)}])
    run = run_emulated(proc, path, tmp_path / "run.mcap")
    events = assert_complete(run, "turntable", kind)
    assert {"retry", "reconnect"} & set(events), events


@pytest.mark.parametrize("kind", TRANSIENT)
def test_light_source_transient_fault_is_retried(kind, tmp_path):
    proc, path = grid_files(tmp_path, "serial", "star", [{"kind": kind, "after": 1, **_params(kind)}])
    run = run_emulated(proc, path, tmp_path / "run.mcap")
    events = assert_complete(run, "star", kind)
    assert {"retry", "reconnect"} & set(events), events
    assert run.emulator("star").on is False


def _in_capture(kind):
    """An action arming ``kind`` on the sensor's stream from the point's capture's request to number its frames (the
    frames before that request are not the capture's)."""
    return lambda devices: devices["sensor"].emulator.faults.inject_on_request(kind, 1, after=2, **_params(kind))


@pytest.mark.parametrize("kind,event", [("no_reply", "dropped_frames"), ("delayed_reply", "retry"),
                                        ("corrupt", "corrupted_frames"), ("drop_connection", "reconnect")])
def test_sensor_stream_transient_fault_loses_no_point(kind, event, tmp_path):
    proc, path = grid_files(tmp_path, "serial")
    run = run_emulated(proc, path, tmp_path / "run.mcap", at_point={4: _in_capture(kind)})
    events = assert_complete(run, "sensor", kind)
    assert event in events, events
    reader = RunLogReader(run.path)
    captures = [reader.readings(t, d)[2] for t, _, d in reader.messages if t == "/sensor/sensor/readings"]
    assert [sum(len(r) for r in rs) for rs in captures] == [FRAMES] * POINTS
