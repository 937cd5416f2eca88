"""Star sensor receiving centroid telemetry frames over UDP or a serial stream (pyserial URL, pty, port).

``capture(n)`` discards what arrived before the call and the ``discard_first`` frames after it (default 1:
its exposure, or its rendering by an emulator, may have begun before the call, i.e. while the table was
still moving), then returns the next ``n`` good frames of its :class:`~metrostand.transport.frame_stream.FrameStream`
(bad CRCs counted as corrupted, counter gaps as dropped, both logged; every received byte recorded raw;
reads retried, the stream re-opened when lost). With ``sync`` (a byte stream only; the emulator supports it)
each capture first asks the sensor to number its next frame (docs/hardware.md): a capture's frames are then
numbered by their place in the run, not by when the capture began, and an emulated sensor's noise, keyed on
that number, reproduces with the seed.
"""
from __future__ import annotations

from typing import Any, Mapping

from metrostand.devices import Identity
from metrostand.plugins.multifov.spots import SPOTS, to_reading
from metrostand.hooks import DeviceContext
from metrostand.transport.frame_stream import FrameStream

from .frame import decode, reader, set_counter


class TelemetrySensor:
    """A star sensor (``spots`` readings, :mod:`metrostand.plugins.multifov.spots`) fed by telemetry frames."""

    def __init__(self, settings: Mapping[str, Any], ctx: DeviceContext):
        self.name = ctx.name
        self.ctx = ctx
        sensor = settings.get("sensor", {})
        self.fov_ids = tuple(f["id"] for f in sensor.get("fovs", [])) or tuple(settings.get("fov_ids", (1,)))
        self.image_size_px = tuple(sensor.get("image_size_px", settings.get("image_size_px", (2048, 2048))))
        self.pixel_pitch_mm = float(sensor.get("pixel_pitch_mm", settings.get("pixel_pitch_mm", 0.0055)))
        self.discard_first = int(settings.get("discard_first", 1))
        self.serial = str(settings.get("serial", ""))
        self.stream = FrameStream(ctx, dict(settings), reader(), decode, set_counter, "receive telemetry")
        self.counters = self.stream.counters

    def identify(self) -> Identity:
        return Identity("telemetry", "multi-FOV star sensor stream", self.serial, "frame v1")

    def describe(self) -> list:
        return [SPOTS]

    def capture(self, n_frames: int) -> list:
        out = self.stream.frames(n_frames + self.discard_first)
        for f in out:
            f.meta.update(dropped=self.counters["dropped"], corrupted=self.counters["corrupted"])
        return [to_reading(out[self.discard_first:])]

    def close(self) -> None:
        self.stream.close()
