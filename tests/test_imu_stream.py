"""The IMU frame stream (imu/serial_imu): the frame codec, scripted byte dialogues on a real pty, and the
emulator's faults (dropped, corrupted, delayed frames) over a pty, TCP and UDP; every loss is counted and logged."""
from __future__ import annotations

import os
import socket
import threading
import tty

import numpy as np
import pytest

from metrostand.conformance import recording_context
from metrostand.plugins.imu_stream import frame as fr
from metrostand.plugins.imu_stream import make_imu
from metrostand.plugins.telemetry_sensor import frame as telemetry
from metrostand.transport.frame_stream import MARK
from metrostand.transport.framing import crc16_ccitt_false

G = 9.80665


def _frame(counter: int, t_s: float = 0.0, acc=(0.0, 0.0, G), gyr=(0.0, 0.0, 0.0), status: int = 0) -> bytes:
    a, _ = fr.counts(np.array([acc]), fr.ACC_LSB)
    g, _ = fr.counts(np.array([gyr]), fr.GYR_LSB)
    return fr.encode(counter, t_s, tuple(a[0].tolist()), tuple(g[0].tolist()), status)


def test_frame_layout_and_round_trip():
    angles = fr.angle_counts(np.array([[190.0, -45.5, 359.999999]]))[0]
    data = fr.encode(0x01020304, 1.5, (1, -2, 3), (-4, 5, -6), fr.LATCHED, tuple(angles.tolist()))
    assert len(data) == fr.FRAME_SIZE == 54 and data[:2] == b"\xeb\x94" and data[2] == 1 and data[3] == fr.LATCHED
    assert data[4:8] == bytes([4, 3, 2, 1]) and int.from_bytes(data[8:16], "little") == 1_500_000
    assert int.from_bytes(data[16:20], "little", signed=True) == 1 and int.from_bytes(data[36:40], "little", signed=True) == -6
    assert int.from_bytes(data[40:44], "little", signed=True) == -170_000_000  # 190° wrapped into [-180°, 180°)
    assert int.from_bytes(data[52:54], "big") == crc16_ccitt_false(data[:52])
    f = fr.decode(data[2:-2], acc_lsb=0.5, gyr_lsb=0.25)
    assert (f.counter, f.t_s, f.acc, f.gyr) == (0x01020304, 1.5, (0.5, -1.0, 1.5), (-1.0, 1.25, -1.5))
    assert f.table_deg == pytest.approx((-170.0, -45.5, -1e-6))
    assert np.isnan(fr.decode(_frame(1)[2:-2]).table_deg).all()  # no latch: NaN, never a made-up angle


def test_counts_round_to_the_lsb_and_flag_over_range():
    raw, over = fr.counts(np.array([[G, -1e-7, 0.4e-6], [3000.0, 0.0, -3000.0]]), fr.ACC_LSB)
    assert raw[0].tolist() == [9806650, 0, 0] and not over[0]
    assert raw[1].tolist() == [2**31 - 1, 0, -(2**31 - 1)] and over[1]


def test_reader_resyncs_after_garbage_at_every_split():
    frames = [_frame(k, k * 1e-3) for k in range(5)]
    bad = bytearray(frames[2])
    bad[30] ^= 0x01
    wrong_version = b"\xeb\x94\x07" + frames[0][3:]
    star = telemetry.encode(9, 0.0, [])  # another sensor's frame on the same line: skipped, not taken for one
    stream = b"\x00\xeb" + frames[0] + wrong_version + frames[1] + bytes(bad) + star + b"\xeb\x94" + frames[3] + frames[4]
    for size in range(1, 60):
        r = fr.reader()
        got = [fr.decode(b).counter for i in range(0, len(stream), size) for b in r.feed(stream[i:i + size])]
        assert got == [0, 1, 3, 4], size
        assert r.corrupted == 3, size  # the wrong version, the bad CRC, the sync word with no frame after it


def test_counter_requests_are_parsed_whole():
    data = b"xx" + fr.set_counter(7) + fr.set_counter(MARK | 40) + fr.set_counter(3)[:4]
    assert fr.counter_requests(data) == [7, MARK | 40]


class Pty:
    """The test plays the IMU on the master end of a real pty; the driver opens the slave as its serial port."""

    def __init__(self):
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.path = os.ttyname(self.slave)

    def close(self):
        os.close(self.master)
        os.close(self.slave)


def _dialogue(line: Pty, answers: list[bytes], seen: list[bytes]) -> threading.Thread:
    """For each answer: read the driver's 6-byte counter request, then write the answer's bytes."""
    def run():
        for answer in answers:
            seen.append(os.read(line.master, 6))
            os.write(line.master, answer)
    t = threading.Thread(target=run, daemon=True)
    t.start()
    return t


def test_scripted_dialogue_numbering_gaps_and_corruption_are_reported():
    line = Pty()
    ctx, events = recording_context("imu")
    imu = make_imu({"url": line.path, "sync": True, "timeout_s": 0.5, "retries": 1}, ctx)
    stale = _frame(0 | 57, 0.0)  # in flight from before the request (top bit clear): skipped
    corrupted = bytearray(_frame(MARK | 3, 0.003))
    corrupted[20] ^= 0xFF
    first = (stale + b"\x13\x37" + _frame(MARK | 0, 0.000, acc=(0.1, -0.2, G)) + _frame(MARK | 1, 0.001) + _frame(MARK | 2, 0.002)
             + bytes(corrupted) + _frame(MARK | 5, 0.005) + _frame(MARK | 6, 0.006))  # 3 corrupted, 4 never sent
    second = _frame(MARK | 7, 0.007) + _frame(5, 0.010) + _frame(6, 0.011)  # the first capture's late frame, then ours
    seen: list[bytes] = []
    t = _dialogue(line, [first, second], seen)
    try:
        (a,) = imu.capture(5)
        (b,) = imu.capture(2)
    finally:
        t.join(2)
        imu.close()
        line.close()
    assert seen == [fr.set_counter(MARK | 0), fr.set_counter(5)]  # "number your next frame 0 / 5", top bit flipped
    assert a.counter.tolist() == [0, 1, 2, 5, 6] and b.counter.tolist() == [5, 6]
    assert a.values["acc"][0] == pytest.approx([0.1, -0.2, G]) and a.t_s.tolist() == [0.0, 0.001, 0.002, 0.005, 0.006]
    assert imu.counters == {"frames": 7, "dropped": 2, "corrupted": 1}
    kinds = [(k, f["count"]) for k, f in events if k in ("dropped_frames", "corrupted_frames")]
    assert kinds == [("corrupted_frames", 1), ("dropped_frames", 2)]
    assert [x for d, x in ctx.raw if d == "tx"] == seen and any(d == "rx" for d, _ in ctx.raw)


def test_free_running_counter_wraps_without_a_gap():
    """No numbering (UDP, or sync off): the IMU's own uint32 counter, unwrapped; a wrap is no gap. The bytes come
    one read at a time from a replay port (what ``metrostand replay`` feeds the driver)."""
    from types import SimpleNamespace

    from metrostand.plugins.imu_stream.driver import SerialImu
    from metrostand.transport.replaying import ChunkPort

    counters = [2**32 - 2, 2**32 - 1, 0, 1, 3]
    wire = b"".join(_frame(c, k * 1e-3) for k, c in enumerate(counters))
    tape = SimpleNamespace(transport=[("rx", wire[i:i + 20]) for i in range(0, len(wire), 20)], device="imu")
    ctx, events = recording_context("imu")
    imu = SerialImu({"url": "replay"}, ctx)
    imu.stream.use_port(ChunkPort(tape))
    (r,) = imu.capture(5)
    assert r.counter.tolist() == [2**32 - 2, 2**32 - 1, 2**32, 2**32 + 1, 2**32 + 3]
    assert imu.counters["dropped"] == 1 and [f["count"] for k, f in events if k == "dropped_frames"] == [1]


def test_emulator_adds_the_noise_its_settings_give_the_source():
    """The emulator's source is noise-free and the noise it adds per sample index is the settings' (through the
    source's public :attr:`noise_models`, defaults filled in)."""
    from metrostand.plugins.imu.simulate import Noise
    from metrostand.plugins.imu.source import TableTrack, source_from_settings
    from metrostand.plugins.imu_stream.emulator import quiet_source

    settings = {"noise": {"acc": {"white": 0.01, "instability": 1e-4, "tau_s": 50}, "gyr": {"random_walk": 1e-6}}}
    assert source_from_settings(settings).noise_models == (Noise(0.01, 1e-4, 50.0), Noise(2e-4, random_walk=1e-6))
    quiet, noise = quiet_source(settings)
    assert noise == source_from_settings(settings).noise_models
    z = np.zeros((4, 3))
    a = quiet.outputs(TableTrack(z, z, z), np.random.default_rng(1))
    b = quiet.outputs(TableTrack(z, z, z), np.random.default_rng(2))
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])


# -- the emulator's faults -----------------------------------------------------------------------
def _free_udp() -> str:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return f"127.0.0.1:{port}"


@pytest.fixture(params=["pty", "tcp", "udp"])
def emulated(request):
    ctx, events = recording_context("imu")
    emu = {"rate_hz": 1000, "angles_deg": {"outer": 90.0}, "noise": {"acc": {"white": 0.0}, "gyr": {"white": 0.0}}}
    settings = {"rate_hz": 1000, "timeout_s": 0.25, "retries": 3, "emulator": emu}
    if request.param == "pty":
        emu["listen"] = "pty"
    if request.param == "udp":
        settings["udp"] = _free_udp()
    imu = make_imu(settings, ctx)
    yield request.param, imu, events
    imu.close()
    for close in ctx.on_close:
        close()


def _inject(imu, link: str, kind: str, count: int, **params) -> None:
    """Fault frames inside the next capture: counted from its numbering request (byte streams), or from now with a
    wide margin (UDP has no request: the capture must begin within 200 frames, 0.2 s)."""
    if link == "udp":
        imu.emulator.faults.inject(kind, count, after=200, **params)
    else:
        imu.emulator.faults.inject_on_request(kind, count, after=20, **params)


def _gaps(counter: np.ndarray) -> list[int]:
    return [int(d) - 1 for d in np.diff(counter) if d != 1]


def test_dropped_frames_are_counted_and_logged(emulated):
    link, imu, events = emulated
    imu.capture(10)
    _inject(imu, link, "no_reply", 3)
    (r,) = imu.capture(600)
    assert _gaps(r.counter) == [3] and imu.counters["dropped"] == 3
    assert sum(f["count"] for k, f in events if k == "dropped_frames") == 3
    assert r.values["acc"] == pytest.approx(np.tile([0.0, G, 0.0], (600, 1)), abs=1e-6)  # outer 90°: g along y


def test_corrupted_frames_are_rejected_and_counted(emulated):
    link, imu, events = emulated
    imu.capture(10)
    _inject(imu, link, "corrupt", 2)
    (r,) = imu.capture(600)
    assert imu.counters["corrupted"] == 2 and sum(f["count"] for k, f in events if k == "corrupted_frames") == 2
    assert sum(_gaps(r.counter)) == 2 and imu.counters["dropped"] == 2  # a rejected frame leaves its gap too
    assert r.values["acc"] == pytest.approx(np.tile([0.0, G, 0.0], (600, 1)), abs=1e-6)  # nothing of a bad frame kept


def test_delayed_frames_arrive_late_with_their_times_and_nothing_lost(emulated):
    link, imu, events = emulated
    imu.capture(10)
    _inject(imu, link, "delayed_reply", 1, delay_s=0.6)  # longer than timeout_s: the reads time out and are retried
    (r,) = imu.capture(900)
    assert _gaps(r.counter) == [] and imu.counters["dropped"] == imu.counters["corrupted"] == 0
    assert [f["reason"] for k, f in events if k == "retry"][:1] == ["no frame within 0.25 s"]
    assert np.allclose(np.diff(r.t_s), 1e-3, atol=2e-6)  # sampled on time, only delivered late


@pytest.mark.parametrize("listen", ["pty", "127.0.0.1:0"])
def test_metrostand_emulate_imu_serves_the_driver(listen, tmp_path):
    """``metrostand emulate imu`` in the foreground; the driver opens the stream it prints and numbers its samples."""
    import re
    import subprocess
    import sys

    settings = tmp_path / "imu.yaml"
    settings.write_text("rate_hz: 500\nangles_deg: {outer: 90}\nnoise: {acc: {white: 0}, gyr: {white: 0}}\n")
    proc = subprocess.Popen([sys.executable, "-m", "metrostand.cli", "emulate", "imu", "--listen", listen, "--settings",
                             str(settings)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        url = re.search(r"'url': '([^']+)'", line)
        assert url, line + proc.stderr.read()
        ctx, _ = recording_context("imu")
        imu = make_imu({"url": url.group(1), "rate_hz": 500, "sync": True, "timeout_s": 1.0}, ctx)
        try:
            (r,) = imu.capture(50)
        finally:
            imu.close()
    finally:
        proc.terminate()
        proc.wait(5)
    assert r.counter.tolist() == list(range(50)) and np.allclose(np.diff(r.t_s), 2e-3, atol=2e-6)
    assert r.values["acc"] == pytest.approx(np.tile([0.0, G, 0.0], (50, 1)), abs=1e-6)


def test_metrostand_emulate_imu_rejects_bad_settings_in_one_line(tmp_path):
    import subprocess
    import sys

    bad = tmp_path / "bad.yaml"
    bad.write_text("truth: {acc.q: 1}\n")
    out = subprocess.run([sys.executable, "-m", "metrostand.cli", "emulate", "imu", "--settings", str(bad)],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and out.stderr.count("\n") == 1 and "acc.q not base parameters" in out.stderr, out.stderr
