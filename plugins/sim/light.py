"""Simulated single-star simulator: a light source with on/off and a relative level 0..1."""
from __future__ import annotations

from typing import Any

from metrostand.devices import Identity, LightState
from metrostand.hooks import DeviceContext
from metrostand.status import DeviceError

SETTINGS_SCHEMA = {
    "type": "object",
    "additionalProperties": False,
    "properties": {"level": {"type": "number", "minimum": 0, "maximum": 1}, "serial": {"type": "string"}},
}


class SimStarSimulator:
    """A :class:`metrostand.devices.LightSource` (and ``Checkpointable``) that only keeps its state."""

    def __init__(self, name: str, level: float = 1.0, serial: str = "SIM-STAR-1"):
        self.name = name
        self._on = False
        self._level = float(level)
        self.serial = serial

    def identify(self) -> Identity:
        return Identity("metrostand", "sim-single-star-simulator", self.serial, "sim")

    def set_on(self, on: bool) -> None:
        self._on = bool(on)

    def set_level(self, level: float) -> None:
        if not 0.0 <= level <= 1.0:
            raise DeviceError(self.name, f"level {level} outside 0..1")
        self._level = float(level)

    def state(self) -> LightState:
        return LightState(self._on, self._level)

    def snapshot(self) -> dict[str, Any]:
        return {"on": self._on, "level": self._level}

    def restore(self, state: dict[str, Any]) -> None:
        self._on, self._level = bool(state["on"]), float(state["level"])

    def close(self) -> None:
        self._on = False


def make_light(settings: dict[str, Any], ctx: DeviceContext) -> SimStarSimulator:
    return SimStarSimulator(ctx.name, settings.get("level", 1.0), settings.get("serial", "SIM-STAR-1"))
