"""Star sensor receiving centroid telemetry frames over UDP or a serial stream (pyserial URL, pty, port).

``capture(n)`` discards what arrived before the call and the ``discard_first`` frames after it (default 1:
its exposure, or its rendering by an emulator, may have begun before the call, i.e. while the table was
still moving), then returns the next ``n`` good frames; frames
with a bad CRC are counted as corrupted, gaps in the frame counter as dropped (both in ``counters``,
on every frame's ``meta`` and logged through ``record_event``); every received byte is recorded raw.
A read that brings no frame within ``timeout_s`` is retried; the stream is re-opened when lost.
"""
from __future__ import annotations

import socket
from typing import Any, Mapping

from metrostand.devices import Identity
from metrostand.plugins.multifov.spots import SPOTS, StarFrame, to_reading
from metrostand.hooks import DeviceContext
from metrostand.status import DeviceError
from metrostand.transport.line_server import parse_listen
from metrostand.transport.retry import Transient, with_retries
from metrostand.transport.serial_line import close_port, open_serial, waiting

from .frame import decode, reader


class TelemetrySensor:
    """A star sensor (``spots`` readings, :mod:`metrostand.plugins.multifov.spots`) fed by telemetry frames."""

    def __init__(self, settings: Mapping[str, Any], ctx: DeviceContext):
        self.name = ctx.name
        self.ctx = ctx
        sensor = settings.get("sensor", {})
        self.fov_ids = tuple(f["id"] for f in sensor.get("fovs", [])) or tuple(settings.get("fov_ids", (1,)))
        self.image_size_px = tuple(sensor.get("image_size_px", settings.get("image_size_px", (2048, 2048))))
        self.pixel_pitch_mm = float(sensor.get("pixel_pitch_mm", settings.get("pixel_pitch_mm", 0.0055)))
        self.timeout_s = float(settings.get("timeout_s", 0.5))
        self.retries = int(settings.get("retries", 2))
        self.discard_first = int(settings.get("discard_first", 1))
        self.udp = settings.get("udp")
        self.url = settings.get("url")
        self.baudrate = int(settings.get("baudrate", 921600))
        self.reader = reader()
        self.counters = {"frames": 0, "dropped": 0, "corrupted": 0}
        self._last: int | None = None
        self._port: Any = None
        self._sock: socket.socket | None = None
        if self.udp:
            self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
            self._sock.bind(parse_listen(self.udp))
            self._sock.settimeout(self.timeout_s)

    def identify(self) -> Identity:
        return Identity("telemetry", "multi-FOV star sensor stream", "", "frame v1")

    # -- stream ----------------------------------------------------------------------------------
    def _receive(self) -> bytes:
        if self._sock is not None:
            try:
                return self._sock.recv(65536)
            except socket.timeout:
                return b""
        if self._port is None:
            self._port = open_serial(self.url, self.baudrate, self.timeout_s)
        return self._port.read(max(1, waiting(self._port)))

    def _flush(self) -> None:
        if self._sock is not None:
            self._sock.setblocking(False)
            try:
                while True:
                    self._sock.recv(65536)
            except BlockingIOError:
                pass
            finally:
                self._sock.settimeout(self.timeout_s)
        elif self._port is not None:
            self._port.reset_input_buffer()
        self.reader.reset()
        self._last = None

    def _next_batch(self) -> list[StarFrame]:
        try:
            data = self._receive()
        except OSError as exc:
            if self._port is not None:
                close_port(self._port)
                self._port = None
            self.ctx.record_event("reconnect", {"device": self.name, "url": self.url, "reason": str(exc)})
            raise Transient(f"stream lost ({exc})") from None
        if not data:
            raise Transient(f"no frame within {self.timeout_s} s")
        self.ctx.record_bytes("rx", data)
        before = self.reader.corrupted
        frames = [decode(b) for b in self.reader.feed(data)]
        if self.reader.corrupted > before:
            n = self.reader.corrupted - before
            self.counters["corrupted"] += n
            self.ctx.record_event("corrupted_frames", {"device": self.name, "count": n})
        for f in frames:
            if self._last is not None:
                gap = (f.counter - self._last - 1) & 0xFFFFFFFF
                if gap:
                    self.counters["dropped"] += gap
                    self.ctx.record_event("dropped_frames", {"device": self.name, "count": gap, "before": f.counter})
            self._last = f.counter
            self.counters["frames"] += 1
            f.meta.update(dropped=self.counters["dropped"], corrupted=self.counters["corrupted"])
        return frames

    def describe(self) -> list:
        return [SPOTS]

    def capture(self, n_frames: int) -> list:
        self._flush()
        out: list[StarFrame] = []
        while len(out) < n_frames + self.discard_first:
            out += with_retries(self.ctx, "receive telemetry", self.retries, self._next_batch, self.udp or self.url or "")
        return [to_reading(out[self.discard_first:self.discard_first + n_frames])]

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
        if self._port is not None:
            close_port(self._port)
