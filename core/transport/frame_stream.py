"""A sensor's stream of numbered, CRC-checked binary frames over UDP or a byte stream (serial port, pty, ``socket://``).

:meth:`FrameStream.frames` discards what arrived before the call, then returns the next good frames; frames
with a bad CRC are counted as corrupted, gaps in the frame counter as dropped (both in ``counters`` and
logged through ``record_event``: never silently); every received byte is recorded raw. A read that brings
no frame within ``timeout_s`` is retried; the stream is re-opened when lost. With ``sync`` (a byte stream
only) each call first asks the sensor to number its next frame ``taken`` (the frames earlier calls
received), the counter's top bit flipped from one call to the next so that frames still in flight from
before the request are told apart and skipped (docs/hardware.md): a call's frames are then numbered by
their place in the run, whatever the timing.
"""
from __future__ import annotations

import socket
from typing import Any, Callable, Protocol

from ..hooks import DeviceContext
from ..status import DeviceError
from .framing import FrameReader
from .line_server import parse_listen
from .retry import Transient, with_retries
from .serial_line import close_port, open_serial, waiting

MARK = 0x80000000  # the counter's top bit: which numbering request a frame answers
INDEX_MASK = 0x7FFFFFFF  # the frame's index in the run, under ``sync``


class Numbered(Protocol):
    counter: int


class FrameStream:
    """Frames of one sensor: ``reader`` cuts the bytes into CRC-checked bodies, ``decode`` makes each a frame with a
    ``counter`` (uint32, wrapping), ``request(n)`` is the bytes asking the sensor to number its next frame n."""

    def __init__(self, ctx: DeviceContext, settings: dict[str, Any], reader: FrameReader,
                 decode: Callable[[bytes], Numbered], request: Callable[[int], bytes], what: str = "receive frames"):
        self.ctx, self.name, self.what = ctx, ctx.name, what
        self.reader, self.decode, self.request = reader, decode, request
        self.timeout_s = float(settings.get("timeout_s", 0.5))
        self.retries = int(settings.get("retries", 2))
        self.udp = settings.get("udp")
        self.url = settings.get("url")
        self.baudrate = int(settings.get("baudrate", 921600))
        self.sync = bool(settings.get("sync", False)) and not self.udp
        self.taken = 0  # frames received by calls: the next call's first number under ``sync``
        self.calls = 0
        self.counters = {"frames": 0, "dropped": 0, "corrupted": 0}
        self._awaiting: int | None = None  # the top bit of the frames the current call asked to be numbered
        self._last: int | None = None
        self._port: Any = None
        self._sock: socket.socket | None = None
        if self.udp:
            self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
            self._sock.bind(parse_listen(self.udp))
            self._sock.settimeout(self.timeout_s)

    @property
    def where(self) -> str:
        return self.udp or self.url or ""

    def use_port(self, port: Any) -> None:
        """Read the stream from ``port``, an open pyserial-like port, instead of opening ``url`` (a replay feeds the
        recorded bytes this way: :class:`~metrostand.transport.replaying.ChunkPort`)."""
        self._port = port

    def frames(self, count: int) -> list[Any]:
        """The next ``count`` good frames after the call (earlier input flushed, numbered first under ``sync``)."""
        self._flush()
        self._awaiting = self._number_frames() if self.sync else None
        out: list[Any] = []
        while len(out) < count:
            out += with_retries(self.ctx, self.what, self.retries, self._next_batch, self.where)
        self.taken += count
        return out[:count]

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
            try:
                self._port.reset_input_buffer()
            except OSError as exc:  # reset or closed while idle: the next read opens the stream again
                self._lost(exc)
        self.reader.reset()
        self._last = None

    def _lost(self, exc: OSError) -> None:
        if self._port is not None:
            close_port(self._port)
            self._port = None
        self.ctx.record_event("reconnect", {"device": self.name, "url": self.url, "reason": str(exc)})

    def _next_batch(self) -> list[Any]:
        try:
            data = self._receive()
        except OSError as exc:
            self._lost(exc)
            raise Transient(f"stream lost ({exc})") from None
        if not data:
            raise Transient(f"no frame within {self.timeout_s} s")
        self.ctx.record_bytes("rx", data)
        before = self.reader.corrupted
        frames = [self.decode(b) for b in self.reader.feed(data)]
        if self.reader.corrupted > before:
            n = self.reader.corrupted - before
            self.counters["corrupted"] += n
            self.ctx.record_event("corrupted_frames", {"device": self.name, "count": n})
        kept = []
        for f in frames:
            if self._awaiting is not None:  # sent before the call's numbering request: the top bit tells
                if f.counter & MARK != self._awaiting:
                    continue
                self._last = ((self._awaiting | self.taken) - 1) & 0xFFFFFFFF  # a lost first frame is a gap too
                self._awaiting = None
            kept.append(f)
            if self._last is not None:
                gap = (f.counter - self._last - 1) & 0xFFFFFFFF
                if gap:
                    self.counters["dropped"] += gap
                    self.ctx.record_event("dropped_frames", {"device": self.name, "count": gap, "before": f.counter})
            self._last = f.counter
            self.counters["frames"] += 1
        return kept

    def _number_frames(self) -> int:
        """Ask the sensor to number the next frame ``taken``, its top bit flipped from the last call's; returns the bit."""
        mark = MARK if self.calls % 2 == 0 else 0  # the free-running numbering starts with the bit clear
        self.calls += 1
        request = self.request(mark | self.taken)
        self.ctx.record_bytes("tx", request)
        try:
            if self._port is None:
                self._port = open_serial(self.url, self.baudrate, self.timeout_s)
            self._port.write(request)
        except OSError as exc:
            self._lost(exc)
            raise DeviceError(self.name, f"cannot ask {self.url} to number its frames: {exc}") from None
        return mark

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
        if self._port is not None:
            close_port(self._port)
