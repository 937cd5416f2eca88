"""Driver of a single-star simulator on a serial line (SCPI-style: ``:outp 0|1``, ``:lev X``, ``:outp?;:lev?``)."""
from __future__ import annotations

from typing import Any, Mapping

from metrostand.devices import Identity, LightState
from metrostand.hooks import DeviceContext
from metrostand.status import DeviceError
from metrostand.transport.scpi import FLOAT, INT, ScpiLink
from metrostand.transport.serial_line import LineTransport


class StarSimulator:
    """A :class:`~metrostand.devices.LightSource`; level is relative output 0..1."""

    def __init__(self, settings: Mapping[str, Any], ctx: DeviceContext, transport: LineTransport | None = None):
        self.name = ctx.name
        self.io = transport or LineTransport(settings["url"], ctx, baudrate=settings.get("baudrate", 115200),
                                             timeout_s=settings.get("timeout_s", 0.5), retries=settings.get("retries", 2))
        self.link = ScpiLink(self.io, self.name)

    def identify(self) -> Identity:
        return Identity(*self.link.identify())

    def set_on(self, on: bool) -> None:
        self.link.exchange(f":outp {1 if on else 0}")

    def set_level(self, level: float) -> None:
        if not 0.0 <= level <= 1.0:
            raise DeviceError(self.name, f"level {level} outside 0..1")
        self.link.exchange(f":lev {level:.4f}")

    def state(self) -> LightState:
        on, level = self.link.exchange(":outp?;:lev?", (INT, FLOAT))
        return LightState(on == "1", float(level))

    def close(self) -> None:
        self.io.close()
