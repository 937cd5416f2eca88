"""The simulated inclinometer: tilt (deg) about the turntable's outer axis, plus a temperature channel.

Model: ``tilt = bias_deg + (1 + scale) * outer_true_deg + N(0, noise_deg)``, samples every
``1 / rate_hz`` s of the stand clock; the noise of a capture depends only on (seed, its first sample
counter), so a resumed run reproduces an uninterrupted one.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from metrostand.devices import Identity
from metrostand.readings import Channel, Reading

SETTINGS_SCHEMA = {"type": "object", "additionalProperties": False, "required": ["mounted_on"], "properties": {
    "mounted_on": {"type": "string"}, "rate_hz": {"type": "number", "exclusiveMinimum": 0},
    "bias_deg": {"type": "number"}, "scale": {"type": "number"}, "noise_deg": {"type": "number", "minimum": 0}}}
CHANNELS = [Channel("tilt", "<f8", (), "deg", description="tilt about the outer axis"),
            Channel("temperature", "<f4", (), "degC", description="sensor temperature")]


class SimInclinometer:
    def __init__(self, settings: dict[str, Any], ctx: Any):
        self.name, self.clock = ctx.name, ctx.clock
        self.stage = ctx.peer(settings["mounted_on"])
        self.rate_hz = float(settings.get("rate_hz", 100.0))
        self.bias, self.scale = float(settings.get("bias_deg", 0.0)), float(settings.get("scale", 0.0))
        self.noise = float(settings.get("noise_deg", 0.001))
        self.seed = ctx.seed or 0
        self.counter = 0
        self.frame_period_s = 1.0 / self.rate_hz  # the plan's duration estimate of a capture

    def identify(self) -> Identity:
        return Identity("example", "sim-inclinometer", "INC-1", "sim")

    def describe(self) -> list[Channel]:
        return list(CHANNELS)

    def capture(self, n_frames: int) -> list[Reading]:
        k = self.counter + np.arange(n_frames)
        t = self.clock.now() + np.arange(n_frames) / self.rate_hz
        outer = self.stage.position()["outer"]
        noise = np.random.default_rng([self.seed, self.counter]).normal(0.0, self.noise, n_frames)
        tilt = self.bias + (1.0 + self.scale) * outer + noise
        temperature = np.full(n_frames, 21.5, np.float32)
        self.counter += n_frames
        self.clock.sleep(n_frames / self.rate_hz)
        return [Reading(t, {"tilt": tilt, "temperature": temperature}, k)]

    def snapshot(self) -> dict[str, Any]:
        return {"counter": self.counter}

    def restore(self, state: dict[str, Any]) -> None:
        self.counter = int(state["counter"])

    def close(self) -> None:
        pass


def make_inclinometer(settings: dict[str, Any], ctx: Any) -> SimInclinometer:
    return SimInclinometer(settings, ctx)
