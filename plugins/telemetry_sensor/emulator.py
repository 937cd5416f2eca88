"""Emulated star sensor streaming telemetry frames (:mod:`.frame`) over UDP or a TCP stream.

``scene(t_s, counter) -> list[Spot]`` is injected (:func:`.scene.multifov_scene` sees the star through
the multi-FOV model, with noise keyed on the frame counter). A client's counter request (:func:`.frame.set_counter`)
numbers the next frame, so that a capture's frames, and so their noise, do not depend on the stream's timing. Faults per frame: ``no_reply`` drops it (a counter gap), ``corrupt`` flips a byte
(bad CRC), ``delayed_reply`` pauses the stream for ``delay_s``, ``drop_connection`` closes the TCP client.
"""
from __future__ import annotations

import socket
import threading
import time
from typing import Any, Mapping

from metrostand.transport.emulation import FaultPlan, serve_until_interrupted
from metrostand.transport.line_server import parse_listen

from .frame import counter_requests, encode
from .scene import Scene


class TelemetryEmulator:
    def __init__(self, scene: Scene, settings: Mapping[str, Any] | None = None):
        s = dict(settings or {})
        self.scene = scene
        self.rate_hz = float(s.get("rate_hz", 200.0))
        self.faults = FaultPlan(s.get("faults", ()))
        self.counter = 0
        self._t0 = time.monotonic()
        self._stop = threading.Event()
        self._clients: list[socket.socket] = []
        self._udp_target: tuple[str, int] | None = None
        self._sock: socket.socket | None = None
        self._threads: list[threading.Thread] = []

    def start(self, listen: str | None = None, udp_to: str | None = None) -> dict[str, Any]:
        """Stream to ``udp_to`` (host:port) over UDP, else serve a TCP stream on ``listen``; returns connection settings."""
        if udp_to:
            self._udp_target = parse_listen(udp_to)
            self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            conn = {"udp": f"{self._udp_target[0]}:{self._udp_target[1]}"}
        else:
            host, port = parse_listen(listen)
            self._sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self._sock.bind((host, port))
            self._sock.listen(2)
            self._sock.settimeout(0.05)
            conn = {"url": f"socket://{host}:{self._sock.getsockname()[1]}"}
            self._spawn(self._accept)
        self._spawn(self._stream)
        return conn

    def stop(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(2)
        for c in self._clients:
            c.close()
        if self._sock is not None:
            self._sock.close()

    def _spawn(self, fn) -> None:
        t = threading.Thread(target=fn, daemon=True, name=f"telemetry-{fn.__name__}")
        self._threads.append(t)
        t.start()

    def _accept(self) -> None:
        while not self._stop.is_set():
            try:
                conn, _ = self._sock.accept()
            except (socket.timeout, OSError):
                continue
            self._clients.append(conn)

    def _stream(self) -> None:
        period = 1.0 / self.rate_hz
        next_t = time.monotonic()
        while not self._stop.is_set():
            next_t += period
            delay = next_t - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            self._read_requests()
            t = time.monotonic() - self._t0
            data = encode(self.counter, t, self.scene(t, self.counter))
            self.counter += 1
            kinds = {f.kind: f for f in self.faults.take()}
            if "no_reply" in kinds:
                continue
            if "corrupt" in kinds:
                data = data[:-3] + bytes([data[-3] ^ 0x5A]) + data[-2:]
            if "delayed_reply" in kinds:
                time.sleep(float(kinds["delayed_reply"].params.get("delay_s", 0.5)))
                next_t = time.monotonic()
            self._send(data, drop="drop_connection" in kinds)

    def _read_requests(self) -> None:
        """Counter requests from the stream's clients: the next frame gets the last number asked for."""
        for c in list(self._clients):
            try:
                data = c.recv(4096, socket.MSG_DONTWAIT)
            except (BlockingIOError, InterruptedError):
                continue
            except OSError:
                data = b""
            asked = counter_requests(data)
            if asked:
                self.counter = asked[-1]

    def _send(self, data: bytes, drop: bool) -> None:
        if self._udp_target is not None:
            self._sock.sendto(data, self._udp_target)
            return
        for c in list(self._clients):
            try:
                if drop:
                    raise OSError("dropped")
                c.sendall(data)
            except OSError:
                c.close()
                self._clients.remove(c)


def serve(listen: str | None, settings: dict[str, Any]) -> None:
    from .scene import multifov_scene

    angles = dict(settings.get("angles_deg", {}))
    emu = TelemetryEmulator(multifov_scene(settings.get("sensor", settings), lambda: angles), settings)
    conn = emu.start(listen, settings.get("udp_to"))
    serve_until_interrupted(emu.stop, f"star-sensor telemetry emulator streaming {conn} at {emu.rate_hz} Hz")
