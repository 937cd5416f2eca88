"""CRC-16/CCITT-FALSE, the resynchronising frame reader and the telemetry sensor over UDP and TCP."""
import itertools
import socket

import pytest

from metrostand.conformance import recording_context
from metrostand.plugins.multifov.spots import Spot, frames_of
from metrostand.plugins.telemetry_sensor import frame as tf
from metrostand.plugins.telemetry_sensor import make_sensor
from metrostand.transport.framing import crc16_ccitt_false

SENSOR = {"pixel_pitch_mm": 0.0055, "image_size_px": [2048, 2048], "centroid_sigma_px": 0.0,
          "fovs": [{"id": 1, "f_mm": 64.4}, {"id": 2, "yaw_deg": 120, "pitch_deg": -30, "f_mm": 64.4}]}


def test_crc_check_value():
    assert crc16_ccitt_false(b"123456789") == 0x29B1


def test_reader_resyncs_and_counts_corruption():
    frames = [tf.encode(k, k * 0.01, [Spot(1, 100.5 + k, 200.25, flux=1.0)]) for k in range(4)]
    bad = bytearray(frames[1])
    bad[10] ^= 0xFF
    stream = b"\x00junk" + frames[0] + bytes(bad) + frames[2] + frames[3]
    r = tf.reader()
    got = [tf.decode(b) for chunk in (stream[i:i + 7] for i in range(0, len(stream), 7)) for b in r.feed(chunk)]
    assert [f.counter for f in got] == [0, 2, 3]
    assert r.corrupted == 1
    assert got[1].spots[0].u_px == 102.5


def _free_udp():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return f"127.0.0.1:{port}"


@pytest.mark.parametrize("link", ["udp", "tcp"])
def test_telemetry_counts_dropped_and_corrupted(link):
    ctx, events = recording_context("sensor")
    emu = {"rate_hz": 1000, "angles_deg": {"outer": 0.5}}
    settings = {"sensor": SENSOR, "timeout_s": 0.2, "emulator": emu}
    if link == "udp":
        addr = _free_udp()
        settings["udp"] = addr
        emu["udp_to"] = addr
    sensor = make_sensor(settings, ctx)
    try:
        frames = frames_of(sensor.capture(3))
        assert all(f.spots and f.spots[0].fov == 1 for f in frames)
        faults = sensor.emulator.faults
        if link == "tcp":  # armed by the capture's counter request: its frames, whatever the timing
            faults.inject_on_request("corrupt", 2, after=2)
            faults.inject_on_request("no_reply", 3, after=6)
        else:  # UDP carries no request: armed now, 0.1 s into the stream (a capture clears what came before it)
            faults.inject("corrupt", 2, after=100)
            faults.inject("no_reply", 3, after=104)
        frames = frames_of(sensor.capture(300 if link == "udp" else 30))
        assert sensor.counters["corrupted"] == 2
        assert sensor.counters["dropped"] >= 3
        assert {"corrupted_frames", "dropped_frames"} <= {k for k, _ in events}
        assert all(b - a == 1 for a, b in itertools.pairwise([f.counter for f in frames[-5:]]))
        assert any(d == "rx" for d, _ in ctx.raw)
    finally:
        sensor.close()
        for close in ctx.on_close:
            close()


def test_emulated_sensor_sees_the_table_through_the_model():
    """Centroids move as the emulated turntable turns: the scene reads the table's true angles."""
    from metrostand.plugins.scpi_turntable import make_turntable

    ctx_t, _ = recording_context("table")
    table = make_turntable({"emulator": {"speed": 50.0, "settle_s": 0.01}, "poll_s": 0.001}, ctx_t)
    ctx_s, _ = recording_context("sensor", peer=lambda name: table)
    sensor = make_sensor({"sensor": SENSOR, "emulator": {"rate_hz": 1000, "stage": "table"}}, ctx_s)
    try:
        u0 = frames_of(sensor.capture(1))[0].spots[0]
        table.move_to({"outer": 1.0}).wait(5)
        u1 = frames_of(sensor.capture(1))[0].spots[0]
        # 1 deg about x moves the FOV-1 star by about f*tan(1 deg)/pitch = 204 px along v
        assert abs(abs(u1.v_px - u0.v_px) - 64.4 * 0.017455 / 0.0055) < 1.0
    finally:
        for c in ctx_s.on_close + ctx_t.on_close:
            c()
        table.close()
        sensor.close()
