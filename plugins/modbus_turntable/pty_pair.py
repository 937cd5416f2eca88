"""A null-modem cable in software: two raw ptys whose masters a relay thread bridges (``socat pty,raw pty,raw``).

``PtyPair().start()`` gives two tty paths, ``a`` and ``b``; bytes written to one come out of the other
untouched. The pair keeps its own slave descriptors open, so either end can be closed and re-opened
(a pty's master reads EIO once no slave is open). Like a wire, the relay does not buffer: bytes that
do not fit the receiving tty's input queue (nobody reading) are dropped and counted in ``dropped``, so
the relay never blocks. :meth:`PtyPair.stop` wakes the relay through a pipe, joins it and closes every descriptor.
The emulator serves Modbus RTU on one end when asked for ``listen: pty`` (the driver opens the other);
the RTU tests bridge the emulator and the driver through one.
"""
from __future__ import annotations

import os
import select
import threading
import tty


class PtyPair:
    """Two raw ptys bridged by a thread; ``a`` and ``b`` are the ends' tty paths once started."""

    def __init__(self, name: str = "pty-relay") -> None:
        self.name = name
        self.a = self.b = ""
        self.dropped = 0  # bytes lost to a full receiving queue
        self._fds: list[int] = []
        self._masters: tuple[int, int] = (-1, -1)
        self._wake: tuple[int, int] = (-1, -1)
        self._thread: threading.Thread | None = None

    def start(self) -> "PtyPair":
        (m1, s1), (m2, s2) = os.openpty(), os.openpty()
        for slave in (s1, s2):
            tty.setraw(slave)
        for master in (m1, m2):
            os.set_blocking(master, False)
        self._wake = os.pipe()
        self._fds = [m1, s1, m2, s2, *self._wake]
        self._masters = (m1, m2)
        self.a, self.b = os.ttyname(s1), os.ttyname(s2)
        self._thread = threading.Thread(target=self._relay, name=self.name, daemon=True)
        self._thread.start()
        return self

    def _relay(self) -> None:
        m1, m2 = self._masters
        peer = {m1: m2, m2: m1}
        while True:
            ready, _, _ = select.select([m1, m2, self._wake[0]], [], [])
            if self._wake[0] in ready:
                return
            for src in ready:
                try:
                    data = os.read(src, 4096)
                except BlockingIOError:
                    continue
                try:
                    self.dropped += len(data) - os.write(peer[src], data)
                except BlockingIOError:  # receiving queue full: the bytes are lost, as on a line
                    self.dropped += len(data)

    def stop(self) -> None:
        if self._thread is not None:
            os.write(self._wake[1], b"x")
            self._thread.join(timeout=2)
            if self._thread.is_alive():
                raise RuntimeError("pty relay did not stop")
            self._thread = None
        for fd in self._fds:
            os.close(fd)
        self._fds = []

    def __enter__(self) -> "PtyPair":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
