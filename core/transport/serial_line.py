"""Line-oriented serial transport over pyserial: real ports, ptys and ``socket://host:port`` URLs.

Every read has a timeout; transient faults (no reply, a garbled reply, a lost connection) are retried a
bounded number of times, each retry logged through ``DeviceContext.record_event``; a lost connection is
re-opened before the retry; stale input is flushed before each command; every byte written and read is
recorded through ``DeviceContext.record_bytes``. What is left raises a :class:`DeviceError` naming the
device, the command and what happened.
"""
from __future__ import annotations

import socket
import struct
import time
from typing import Callable, Protocol, TypeVar

from ..hooks import DeviceContext
from .retry import Transient, with_retries

T = TypeVar("T")


class BadReply(ValueError):
    """A reply that does not parse (a garbled line): transient, the command is retried."""


class Port(Protocol):
    """The part of ``serial.Serial`` the transport uses (a scripted port implements it in tests)."""

    timeout: float | None

    @property
    def in_waiting(self) -> int: ...

    def write(self, data: bytes) -> int | None: ...

    def read(self, size: int = 1) -> bytes: ...

    def reset_input_buffer(self) -> None: ...

    def close(self) -> None: ...


def waiting(port: Port) -> int:
    """Bytes ready to read. pyserial's ``socket://`` port only tells 0 or 1 (it selects); ask the socket."""
    sock = getattr(port, "_socket", None)
    if sock is not None:
        import fcntl
        import termios

        try:
            return max(port.in_waiting, struct.unpack("i", fcntl.ioctl(sock.fileno(), termios.FIONREAD, b"\0\0\0\0"))[0])
        except OSError:
            pass
    return port.in_waiting


def close_port(port: Port) -> None:
    """Close a port; a ``socket://`` one without pyserial's 0.3 s pause "for quick reconnects" (the server needs none)."""
    sock = getattr(port, "_socket", None)
    if sock is None:
        port.close()
        return
    try:
        sock.shutdown(socket.SHUT_RDWR)
    except OSError:
        pass
    sock.close()
    port._socket, port.is_open = None, False  # type: ignore[attr-defined]


def open_serial(url: str, baudrate: int, timeout_s: float) -> Port:
    """A pyserial port for a device path, a pty or any pyserial URL (``socket://``, ``loop://``...)."""
    import serial

    return serial.serial_for_url(url, baudrate=baudrate, timeout=timeout_s, write_timeout=timeout_s)


class LineTransport:
    """Commands and one-line replies over a serial line, with timeouts, retries and reconnects."""

    def __init__(self, url: str, ctx: DeviceContext, *, baudrate: int = 115200, timeout_s: float = 0.5,
                 retries: int = 2, eol: bytes = b"\n", opener: Callable[[], Port] | None = None):
        self.url = url
        self.ctx = ctx
        self.timeout_s = float(timeout_s)
        self.retries = int(retries)
        self.eol = eol
        self._open = opener or (lambda: open_serial(url, baudrate, self.timeout_s))
        self._port: Port | None = None
        self.counters = {"reconnects": 0, "timeouts": 0, "bad_replies": 0}

    # -- public ----------------------------------------------------------------------------------
    def query(self, command: str, parse: Callable[[str], T]) -> T:
        """Send ``command``, read one reply line and return ``parse(line)`` (which raises BadReply if garbled)."""
        return with_retries(self.ctx, repr(command), self.retries, lambda: self._attempt(command, parse), self.url)

    def _attempt(self, command: str, parse: Callable[[str], T]) -> T:
        try:
            port = self._connected()
            self._flush(port)
            self._send(port, command.encode("ascii") + self.eol)
            line = self._readline(port)
        except TimeoutError:
            self.counters["timeouts"] += 1
            self._drain()
            raise Transient(f"no reply within {self.timeout_s} s") from None
        except OSError as exc:  # serial.SerialException is an OSError
            self._lost()
            raise Transient(f"connection lost ({exc})") from None
        try:
            return parse(line)
        except BadReply as exc:
            self.counters["bad_replies"] += 1
            raise Transient(f"garbled reply {line!r} ({exc})") from None

    def close(self) -> None:
        if self._port is not None:
            try:
                close_port(self._port)
            finally:
                self._port = None

    # -- internals -------------------------------------------------------------------------------
    def _connected(self) -> Port:
        if self._port is None:
            self._port = self._open()
        return self._port

    def _lost(self) -> None:
        self.close()
        self.counters["reconnects"] += 1
        self.ctx.record_event("reconnect", {"device": self.ctx.name, "url": self.url})
        time.sleep(min(0.05, self.timeout_s))

    def _send(self, port: Port, data: bytes) -> None:
        self.ctx.record_bytes("tx", data)
        port.write(data)

    def _flush(self, port: Port) -> None:
        """Discard stale input (a late reply to an earlier command), recording it."""
        n = waiting(port)
        if n:
            self.ctx.record_bytes("rx", port.read(n))
        port.reset_input_buffer()

    def _drain(self) -> None:
        """After a timeout, swallow a reply still in flight for up to one more timeout."""
        port = self._port
        if port is None:
            return
        deadline = time.monotonic() + self.timeout_s
        try:
            while time.monotonic() < deadline:
                data = port.read(max(1, waiting(port)))
                if data:
                    self.ctx.record_bytes("rx", data)
                    if data.endswith(self.eol):
                        return
        except OSError:
            self._lost()

    def _readline(self, port: Port) -> str:
        buf = bytearray()
        deadline = time.monotonic() + self.timeout_s
        while True:
            chunk = port.read(max(1, waiting(port)))
            if chunk:
                self.ctx.record_bytes("rx", chunk)
                buf += chunk
                i = buf.find(self.eol)
                if i >= 0:
                    return buf[:i].decode("ascii", "replace").strip()
            elif time.monotonic() >= deadline:
                raise TimeoutError
