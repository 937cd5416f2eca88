"""Emulated IMU streaming frames (:mod:`.frame`) over a pty, a TCP stream or UDP, from the one IMU model.

The outputs are those of the simulated IMU (:class:`metrostand.plugins.imu.source.ImuSource`: the model of
imu.md sections 2–4 with a hidden truth, effects and the noise of :class:`~metrostand.plugins.imu.simulate.Noise`)
at the table's true state: ``track(t) -> TableTrack`` at the sample times (an emulated turntable's kinematics,
in-process), or a fixed orientation. Samples are taken every ``1 / rate_hz`` s of ``clock`` (the stand's clock
in-process, so the frame timestamps are on it) and sent in batches of at most ``batch_s`` (the model is
evaluated once per batch). A counter request (:func:`.frame.set_counter`) numbers the next sample and starts
the sample grid at its arrival (the IMU's sync input), so a capture's samples begin when it asks.

Noise is keyed on the sample's index (the counter without its top bit): blocks of :data:`BLOCK` samples, each
drawn from (seed, block) and continuing the bias-instability and random-walk state of the block before, so
a numbered capture's noise depends on the seed and its place in the run, not on the stream's timing.

Faults per frame (``faults`` schedule, :attr:`faults`, or :meth:`FaultPlan.inject_on_request`): ``no_reply`` drops it (a counter gap), ``corrupt``
flips a byte (bad CRC), ``delayed_reply`` holds it and the frames after it back for ``delay_s`` (sampling goes
on: they arrive late, in a burst), ``drop_connection`` closes the TCP clients (over a pty or UDP: the frame is lost).
"""
from __future__ import annotations

import time
from typing import Any, Callable, Mapping

import numpy as np

from metrostand.transport.emulation import FaultPlan, serve_until_interrupted
from metrostand.transport.frame_stream import INDEX_MASK
from metrostand.transport.stream_link import StreamLink

from . import frame as fr

BLOCK = 1024  # samples per noise block
SERIAL = "EMU-IMU-0001"  # the serial it reports without a ``serial`` setting
PTY_FIFO = 65536  # bytes of the IMU's output FIFO on a pty (1200 frames, 1.2 s at 1 kHz) while the line's queue is full
Outputs = tuple[np.ndarray, np.ndarray, "np.ndarray | None"]


class BlockNoise:
    """Noise of sample ``index`` as a function of (seed, index): per triad :class:`Noise` series in blocks."""

    def __init__(self, noise: tuple[Any, Any], rate_hz: float, seed: int):
        from metrostand.plugins.imu.simulate import noise_state

        self.noise, self.rate_hz, self.seed = noise, rate_hz, seed
        self._start_state: dict[int, dict[str, list[list[float]]]] = {0: noise_state()}
        self._cache: dict[int, np.ndarray] = {}

    def _block(self, b: int) -> np.ndarray:
        if b not in self._cache:
            start = max(k for k in self._start_state if k <= b)
            for k in range(start, b + 1):
                state = {key: [list(v) for v in vs] for key, vs in self._start_state[k].items()}
                rng = np.random.default_rng([self.seed, k])
                block = np.concatenate([n.series(BLOCK, self.rate_hz, rng, state, t) for t, n in enumerate(self.noise)], axis=1)
                self._start_state[k + 1] = state
            if len(self._cache) > 4:
                self._cache.clear()
            self._cache[b] = block
        return self._cache[b]

    def __call__(self, index: np.ndarray) -> np.ndarray:
        """(n, 6) noise of acc x y z, gyr x y z at sample indices ``index`` (n,)."""
        out = np.empty((len(index), 6))
        blocks = index // BLOCK
        for b in np.unique(blocks).tolist():
            sel = blocks == b
            out[sel] = self._block(int(b))[index[sel] % BLOCK]
        return out


class ImuEmulator:
    """Streams IMU frames; ``outputs(t) -> (acc (n, 3) m/s², gyr (n, 3) rad/s, latched table angles (n, 3) deg or
    None)`` noise-free at times ``t`` (s of ``clock``), ``noise(index) -> (n, 6)``."""

    def __init__(self, outputs: Callable[[np.ndarray], Outputs], noise: Callable[[np.ndarray], np.ndarray],
                 settings: Mapping[str, Any] | None, clock: Callable[[], float]):
        s = dict(settings or {})
        self.outputs, self.noise = outputs, noise
        self.rate_hz = float(s.get("rate_hz", 200.0))
        self.batch_s = float(s.get("batch_s", 0.02))
        self.acc_lsb = float(s.get("acc_lsb", fr.ACC_LSB))
        self.gyr_lsb = float(s.get("gyr_lsb", fr.GYR_LSB))
        self.faults = FaultPlan(s.get("faults", ()))
        self.counter = int(s.get("counter0", 0)) & 0xFFFFFFFF
        self.serial = str(s.get("serial", SERIAL))  # what it reports as its identity (the driver's identify)
        self.sent = 0  # frames handed to the link (not dropped by a fault)
        self.clock = clock
        self.link = StreamLink("imu-emu", PTY_FIFO)
        self._held: list[bytes] = []
        self._hold_until = 0.0

    def start(self, listen: str | None = None, udp_to: str | None = None) -> dict[str, Any]:
        """Stream to ``udp_to`` (host:port) over UDP, on a pty (``listen: pty``), else over TCP on ``listen``;
        returns the driver's connection settings (``udp`` or ``url``)."""
        return self.link.start(listen, udp_to, self._stream)

    def stop(self) -> None:
        self.link.stop()

    # -- stream ----------------------------------------------------------------------------------
    def _stream(self) -> None:
        period = 1.0 / self.rate_hz
        next_t = self.clock()
        times: list[float] = []
        counters: list[int] = []
        while not self.link.stopped:
            asked = fr.counter_requests(self.link.requests())
            if asked:  # the IMU's sync input: number the next sample and take it now
                self._emit(times, counters)
                times, counters = [], []
                self.link.clear()  # a fresh burst: the output FIFO's stale frames go
                self.counter = asked[-1]
                next_t = self.clock()
                self.faults.counter_requested()
            now = self.clock()
            if next_t > now:
                self._release()
                self.link.drain()
                time.sleep(min(next_t - now, 0.001))
                continue
            times.append(next_t)
            counters.append(self.counter)
            self.counter = (self.counter + 1) & 0xFFFFFFFF
            next_t += period
            if times[-1] - times[0] >= self.batch_s or next_t > self.clock() + self.batch_s:
                self._emit(times, counters)
                times, counters = [], []
        self._emit(times, counters)

    def _emit(self, times: list[float], counters: list[int]) -> None:
        """Sample the batch, encode each frame, apply the faults, send."""
        if not times:
            self._release()
            return
        t = np.asarray(times)
        c = np.asarray(counters, dtype=np.int64)
        acc, gyr, latched = self.outputs(t)
        y = np.concatenate([acc, gyr], axis=1) + self.noise(c & INDEX_MASK)
        a, over_a = fr.counts(y[:, :3], self.acc_lsb)
        g, over_g = fr.counts(y[:, 3:], self.gyr_lsb)
        status = over_a * fr.OVER_ACC + over_g * fr.OVER_GYR + (0 if latched is None else fr.LATCHED)
        angles = np.zeros((len(t), 3), np.int64) if latched is None else fr.angle_counts(latched)
        for k in range(len(t)):
            data = fr.encode(int(c[k]), float(t[k]), tuple(a[k].tolist()), tuple(g[k].tolist()), int(status[k]),
                             tuple(angles[k].tolist()))
            data = self.link.faulted(self.faults.take(), data, 20, self._hold)
            if data is not None:
                self._held.append(data)
        self._release()

    def _hold(self, delay_s: float) -> None:
        """A delayed frame: what is held goes now, this frame and those after it are held for ``delay_s``."""
        self._release()
        self._hold_until = time.monotonic() + delay_s

    def _release(self) -> None:
        """Send the frames held back by a delay once it is over."""
        if self._held and time.monotonic() >= self._hold_until:
            self.link.send(self._held)
            self.sent += len(self._held)
            self._held = []


def table_outputs(source: Any, table: Any | None, clock: Callable[[], float],
                  angles_deg: Mapping[str, float] | None = None) -> Callable[[np.ndarray], Outputs]:
    """Noise-free outputs of ``source`` at times of ``clock``: on an emulated table (its kinematics, its clock
    run at speed 1; the encoder angles latched at the sample times) or, without one, at the fixed ``angles_deg``."""
    from types import SimpleNamespace

    from metrostand.plugins.imu.source import AXES, TableTrack, track_of

    rng = np.random.default_rng(0)  # unused: the source's noise is zero (the emulator adds its own)
    if table is None:
        fixed = np.array([float((angles_deg or {}).get(a, 0.0)) for a in AXES])

        def still(t: np.ndarray) -> Outputs:
            z = np.zeros((len(t), 3))
            return (*source.outputs(TableTrack(np.tile(fixed, (len(t), 1)), z, z), rng), None)

        return still
    if table.clock.speed != 1.0:
        raise ValueError(f"an emulated IMU needs its table at speed 1 (real time), got speed {table.clock.speed}: "
                         "the IMU samples on the stand's clock")
    stage = SimpleNamespace(kinematics=table.axes)

    def on_table(t: np.ndarray) -> Outputs:
        with table.lock:
            track = track_of(stage, t + (table.now() - clock()))
        return (*source.outputs(track, rng), track.angles_deg)

    return on_table


def quiet_source(settings: Mapping[str, Any]) -> tuple[Any, tuple[Any, Any]]:
    """(the settings' :class:`ImuSource` without noise, its noise (acc, gyr)): the emulator adds the noise by index."""
    from dataclasses import replace

    from metrostand.plugins.imu.source import source_from_settings

    src = source_from_settings(settings)
    return replace(src, noise={"acc": {"white": 0.0}, "gyr": {"white": 0.0}}), src.noise_models


def make_emulator(settings: Mapping[str, Any], table: Any | None, clock: Callable[[], float] | None, seed: int) -> ImuEmulator:
    """An emulator of the IMU the settings describe (``truth``, ``truth_seed``, ``effects``, ``noise``, ``site``, ``axes``,
    ``mount_deg``, ``rate_hz`` as the simulated IMU's, plus ``angles_deg`` without a table, ``faults``, ``seed``)."""
    source, noise = quiet_source(settings)
    t0 = time.monotonic()
    clock = clock or (lambda: time.monotonic() - t0)
    outputs = table_outputs(source, table, clock, settings.get("angles_deg"))
    block_noise = BlockNoise(noise, source.rate_hz, int(settings.get("seed", seed)))
    outputs(np.zeros(1) + clock()), block_noise(np.zeros(1, dtype=np.int64))  # imports and first block before streaming
    return ImuEmulator(outputs, block_noise, settings, clock)


def serve(listen: str | None, settings: dict[str, Any]) -> None:
    """``metrostand emulate imu``: a settings value the emulator refuses is a ValueError, which the command names
    the settings file in."""
    emu = make_emulator(settings, None, None, 0)
    conn = emu.start(listen, settings.get("udp_to"))
    serve_until_interrupted(emu.stop, f"IMU emulator streaming {conn} at {emu.rate_hz} Hz")
