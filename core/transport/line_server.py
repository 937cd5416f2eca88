"""Line-protocol emulator server over TCP (``socket://`` for the driver) or a pty, with request faults.

The protocol logic is one callable ``handle(line, protocol_error) -> reply or None`` (no ``eol``);
this module applies the transport faults of :mod:`~metrostand.transport.emulation`: no reply,
delayed reply (``delay_s``), garbled line, dropped connection (TCP: closed before the request is served; over a
pty, which cannot be re-opened under the same name, it acts as no reply: the request is served, its answer
is lost, as on a serial line), and passes ``protocol_error`` on to ``handle``.
"""
from __future__ import annotations

import os
import select
import socket
import threading
import time
import tty
from typing import Callable

from .emulation import FaultPlan, serve_until_interrupted

Handler = Callable[[str, bool], "str | None"]


def garble(data: bytes) -> bytes:
    """A reply mangled on the line: bytes swapped for noise, the line end kept."""
    body = data.rstrip(b"\r\n")
    return bytes(b ^ 0x5A for b in body[: max(1, len(body) // 2)]) + b"#?" + data[len(body):]


def parse_listen(listen: str | None, default_port: int = 0) -> tuple[str, int]:
    """``host:port`` / ``:port`` / ``port`` / ``None`` -> (host, port); host defaults to 127.0.0.1."""
    if not listen:
        return "127.0.0.1", default_port
    host, _, port = listen.rpartition(":")
    if not port.isdigit() or int(port) > 65535:
        raise ValueError(f"expected host:port with a port number 0..65535, got {listen!r}")
    return host or "127.0.0.1", int(port)


def probe_listen(host: str, port: int) -> None:
    """Raise the operating system's error (``OSError``: address in use, not this host's, no such host) that
    listening on ``host:port`` would meet, before a server that reports it less clearly tries (pymodbus)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        probe.bind((host, port))
        probe.listen(1)


def accept_clients(listener: socket.socket, stop: threading.Event, on_client: Callable[[socket.socket], None]) -> None:
    """Accept TCP clients on ``listener`` (which has a timeout) until ``stop`` is set; each goes to ``on_client``
    with TCP_NODELAY set."""
    while not stop.is_set():
        try:
            conn, _ = listener.accept()
        except (socket.timeout, OSError):
            continue
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        on_client(conn)


class LineServer:
    """Serves ``handle`` to one client at a time; :meth:`start_tcp` or :meth:`start_pty`, then :meth:`stop`."""

    def __init__(self, handle: Handler, faults: FaultPlan, eol: bytes = b"\n", name: str = "emulator"):
        self.handle = handle
        self.faults = faults
        self.eol = eol
        self.name = name
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._listener: socket.socket | None = None
        self._conns: list[socket.socket] = []
        self._fds: list[int] = []
        self.address = ""

    # -- starting and stopping -------------------------------------------------------------------
    def start(self, listen: str | None = None) -> str:
        """``listen`` = ``pty`` for a pty, else TCP ``host:port``; returns the driver's URL or port path."""
        return self.start_pty() if listen == "pty" else self.start_tcp(listen)

    def start_tcp(self, listen: str | None = None) -> str:
        """Listen on ``host:port`` (port 0: any free one); returns the driver's ``socket://`` URL."""
        host, port = parse_listen(listen)
        srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        srv.bind((host, port))
        srv.listen(4)
        srv.settimeout(0.1)
        self._listener = srv
        self.address = f"socket://{host}:{srv.getsockname()[1]}"
        self._spawn(self._accept_loop)
        return self.address

    def start_pty(self) -> str:
        """Open a pty pair; returns the slave's path (a serial port the driver opens)."""
        master, slave = os.openpty()
        tty.setraw(slave)
        self._fds += [master, slave]
        self.address = os.ttyname(slave)
        self._spawn(self._pty_loop, master)
        return self.address

    def stop(self) -> None:
        self._stop.set()
        if self._listener is not None:
            self._listener.close()
        for c in list(self._conns):
            c.close()
        for t in self._threads:
            t.join(timeout=2)
        for fd in self._fds:
            try:
                os.close(fd)
            except OSError:
                pass

    def _spawn(self, target: Callable, *args) -> None:
        t = threading.Thread(target=target, args=args, name=f"{self.name}-{target.__name__}", daemon=True)
        self._threads.append(t)
        t.start()

    # -- serving ---------------------------------------------------------------------------------
    def _accept_loop(self) -> None:
        assert self._listener is not None
        accept_clients(self._listener, self._stop, self._serve)

    def _serve(self, conn: socket.socket) -> None:
        self._conns.append(conn)
        self._spawn(self._conn_loop, conn)

    def _conn_loop(self, conn: socket.socket) -> None:
        conn.settimeout(0.1)
        buf = b""
        try:
            while not self._stop.is_set():
                try:
                    data = conn.recv(4096)
                except socket.timeout:
                    continue
                if not data:
                    return
                buf += data
                while self.eol in buf:
                    line, buf = buf.split(self.eol, 1)
                    if not self._answer(line, conn.sendall, can_drop=True):
                        conn.shutdown(socket.SHUT_RDWR)
                        return
        except OSError:
            return
        finally:
            conn.close()
            if conn in self._conns:
                self._conns.remove(conn)

    def _pty_loop(self, master: int) -> None:
        buf = b""

        def send(data: bytes) -> None:
            os.write(master, data)

        while not self._stop.is_set():
            r, _, _ = select.select([master], [], [], 0.1)
            if not r:
                continue
            try:
                data = os.read(master, 4096)
            except OSError:
                return
            buf += data
            while self.eol in buf:
                line, buf = buf.split(self.eol, 1)
                self._answer(line, send, can_drop=False)

    def _answer(self, raw: bytes, send: Callable[[bytes], None], can_drop: bool) -> bool:
        """Answer one line; False when the connection is to be dropped. Without a connection to drop
        (``can_drop`` False: a pty) ``drop_connection`` is ``no_reply``."""
        hits = self.faults.take()
        if "drop_connection" in hits and can_drop:
            return False
        reply = self.handle(raw.decode("ascii", "replace").strip(), "protocol_error" in hits)
        if reply is None or "no_reply" in hits or "drop_connection" in hits:
            return True
        data = reply.encode("ascii") + self.eol
        if "corrupt" in hits:
            data = garble(data)
        if hits.delay_s is not None:
            time.sleep(hits.delay_s)
        send(data)
        return True


def serve_line_emulator(emulator: object, listen: str | None, title: str) -> None:
    """Run an emulator with ``start(listen)`` and a ``server`` LineServer in the foreground."""
    address = emulator.start(listen)  # type: ignore[attr-defined]
    serve_until_interrupted(emulator.server.stop, f"{title} at {address}")  # type: ignore[attr-defined]
