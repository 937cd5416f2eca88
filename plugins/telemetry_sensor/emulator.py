"""Emulated star sensor streaming telemetry frames (:mod:`.frame`) over UDP, a TCP stream or a pty (:class:`StreamLink`).

``scene(t_s, counter) -> list[Spot]`` is injected (:func:`.scene.multifov_scene` sees the star through
the multi-FOV model, with noise keyed on the frame counter). A client's counter request (:func:`.frame.set_counter`)
numbers the next frame, so that a capture's frames, and so their noise, do not depend on the stream's timing. Faults per frame
(``faults`` schedule, :attr:`faults`, or from the next counter request :meth:`FaultPlan.inject_on_request`): ``no_reply`` drops it (a counter gap), ``corrupt`` flips a byte
(bad CRC), ``delayed_reply`` pauses the stream for ``delay_s``, ``drop_connection`` closes the TCP clients (the frame is lost).
"""
from __future__ import annotations

import time
from typing import Any, Mapping

from metrostand.transport.emulation import FaultPlan, serve_until_interrupted
from metrostand.transport.stream_link import StreamLink

from .frame import counter_requests, encode
from .scene import Scene, multifov_scene


SERIAL = "EMU-MFOV-0001"  # the serial it reports without a ``serial`` setting


class TelemetryEmulator:
    def __init__(self, scene: Scene, settings: Mapping[str, Any] | None = None):
        s = dict(settings or {})
        self.scene = scene
        self.serial = str(s.get("serial", SERIAL))  # what it reports as its identity (the driver's identify)
        self.rate_hz = float(s.get("rate_hz", 200.0))
        self.faults = FaultPlan(s.get("faults", ()))
        self.counter = 0
        self._t0 = time.monotonic()
        self.link = StreamLink("telemetry")
        self._next_t = 0.0  # when the next frame is due (time.monotonic)

    def start(self, listen: str | None = None, udp_to: str | None = None) -> dict[str, Any]:
        """Stream to ``udp_to`` (host:port) over UDP, on a pty (``listen: pty``), else serve a TCP stream on ``listen``;
        returns connection settings."""
        self.scene(0.0, 0)  # its first call loads the model's modules (a second under load): before the first frame is due
        return self.link.start(listen, udp_to, self._stream)

    def stop(self) -> None:
        self.link.stop()

    def _stream(self) -> None:
        period = 1.0 / self.rate_hz
        self._next_t = time.monotonic()
        while not self.link.stopped:
            self._next_t += period
            delay = self._next_t - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            asked = counter_requests(self.link.requests())  # the next frame gets the last number asked for
            if asked:
                self.counter = asked[-1]
                self.faults.counter_requested()
            t = time.monotonic() - self._t0
            data = encode(self.counter, t, self.scene(t, self.counter))
            self.counter += 1
            data = self.link.faulted(self.faults.take(), data, -3, self._pause)
            if data is not None:
                self.link.send([data])

    def _pause(self, delay_s: float) -> None:
        """A delayed frame: the stream stops for ``delay_s``, its period runs on from then."""
        time.sleep(delay_s)
        self._next_t = time.monotonic()


def serve(listen: str | None, settings: dict[str, Any]) -> None:
    angles = dict(settings.get("angles_deg", {}))
    emu = TelemetryEmulator(multifov_scene(settings.get("sensor", settings), lambda: angles), settings)
    conn = emu.start(listen, settings.get("udp_to"))
    serve_until_interrupted(emu.stop, f"star-sensor telemetry emulator streaming {conn} at {emu.rate_hz} Hz")
