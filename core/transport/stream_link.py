"""The sending end of an emulated sensor's frame stream: UDP datagrams, a TCP server's clients, or a pty.

:meth:`StreamLink.start` opens the link, runs the emulator's loop in a thread and returns the driver's connection settings (``udp`` or ``url``);
:meth:`send` hands frames over (one datagram each over UDP); :meth:`requests` returns what the clients wrote
back (counter requests); :meth:`faulted` applies the request faults that hit a frame. On a pty the link keeps up to ``fifo`` bytes of output while the line's input queue
is full (the device's output buffer); older bytes are lost, as on a line. The pty's slave stays open, so the
driver may close and re-open it.
"""
from __future__ import annotations

import os
import select
import socket
import threading
import tty
from typing import Any, Callable

from .emulation import Hits, flip_byte
from .line_server import accept_clients, parse_listen


class StreamLink:
    def __init__(self, name: str = "stream", fifo: int = 65536):
        self.name, self.fifo = name, fifo
        self.clients: list[socket.socket] = []
        self._udp_target: tuple[str, int] | None = None
        self._sock: socket.socket | None = None
        self._fds: list[int] = []
        self._master = -1
        self._out = bytearray()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []

    def start(self, listen: str | None, udp_to: str | None, loop: Callable[[], None]) -> dict[str, Any]:
        """Datagrams to ``udp_to`` (host:port), a pty (``listen: pty``), else a TCP server on ``listen`` (host:port,
        port 0: any free one), and the emulator's ``loop`` in a thread (until :attr:`stopped`); returns the driver's
        connection settings."""
        conn = self._open(listen, udp_to)
        self._threads.append(threading.Thread(target=loop, daemon=True, name=f"{self.name}-stream"))
        self._threads[-1].start()
        return conn

    @property
    def stopped(self) -> bool:
        return self._stop.is_set()

    def _open(self, listen: str | None, udp_to: str | None) -> dict[str, Any]:
        if udp_to:
            self._udp_target = parse_listen(udp_to)
            self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            return {"udp": f"{self._udp_target[0]}:{self._udp_target[1]}"}
        if listen == "pty":
            master, slave = os.openpty()
            tty.setraw(slave)
            os.set_blocking(master, False)
            self._fds, self._master = [master, slave], master
            return {"url": os.ttyname(slave)}
        host, port = parse_listen(listen)
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._sock.bind((host, port))
        self._sock.listen(2)
        self._sock.settimeout(0.05)
        self._threads.append(threading.Thread(target=accept_clients, args=(self._sock, self._stop, self.clients.append),
                                              daemon=True, name=f"{self.name}-accept"))
        self._threads[-1].start()
        return {"url": f"socket://{host}:{self._sock.getsockname()[1]}"}

    def stop(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(2)
        for c in self.clients:
            c.close()
        if self._sock is not None:
            self._sock.close()
        for fd in self._fds:
            os.close(fd)
        self._fds = []

    @property
    def connected(self) -> bool:
        """Whether a connection could be dropped (TCP clients)."""
        return bool(self.clients)

    def requests(self) -> bytes:
        """What the driver wrote since the last call."""
        if self._master >= 0:
            if not select.select([self._master], [], [], 0)[0]:
                return b""
            try:
                return os.read(self._master, 4096)
            except OSError:  # no slave open (the driver re-opening): nothing to read
                return b""
        data = b""
        for c in list(self.clients):
            try:
                data += c.recv(4096, socket.MSG_DONTWAIT)
            except (BlockingIOError, InterruptedError):
                continue
            except OSError:
                pass
        return data

    def send(self, frames: list[bytes]) -> None:
        if self._udp_target is not None:  # one frame per datagram
            for d in frames:
                self._sock.sendto(d, self._udp_target)
            return
        data = b"".join(frames)
        if self._master >= 0:
            self._out += data
            if len(self._out) > self.fifo:
                del self._out[:len(self._out) - self.fifo]
            self.drain()
            return
        for c in list(self.clients):
            try:
                c.sendall(data)
            except OSError:
                c.close()
                self.clients.remove(c)

    def drain(self) -> None:
        """A pty: write what the line's input queue takes now; the rest waits."""
        if self._out:
            try:
                del self._out[:os.write(self._master, self._out)]
            except OSError:  # the queue is full (or no slave open): later
                pass

    def clear(self) -> None:
        """Forget the output not yet written (a pty's)."""
        self._out.clear()

    def faulted(self, hits: Hits, frame: bytes, corrupt_at: int, delay: Callable[[float], None]) -> bytes | None:
        """``frame`` as the faults that hit it leave it: ``None`` when lost (``no_reply``; ``drop_connection``, which
        closes the TCP clients, and over a pty or UDP, with no connection to drop, only loses the frame), byte
        ``corrupt_at`` flipped for ``corrupt``; a ``delayed_reply`` calls ``delay(delay_s)`` first (how the stream is
        late is the emulator's)."""
        if "no_reply" in hits or ("drop_connection" in hits and not self.connected):
            return None
        if hits.delay_s is not None:
            delay(hits.delay_s)
        if "drop_connection" in hits:
            self.drop_clients()
            return None
        return flip_byte(frame, corrupt_at) if "corrupt" in hits else frame

    def drop_clients(self) -> None:
        for c in list(self.clients):
            c.close()
            self.clients.remove(c)
