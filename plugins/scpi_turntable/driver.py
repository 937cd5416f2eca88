"""Driver of an SCPI-style three-axis turntable controller (ACUTROL command style; dialect in docs/hardware.md).

Position mode and demand (``:mode N,pos;:dem:pos N,DEG``), stop by rate mode at rate 0
(``:mode:rate N;:dem:rate N,0``), poll ``:read:pos? N;:read:stat? N``; each message carries
``;*stb?`` (see :mod:`metrostand.transport.scpi`). Rate segments: ``:mode:rate N;:dem:rate N,R``
(R deg/s), the actual rate from ``:read:rate? N``; stopped like a move (rate 0).
"""
from __future__ import annotations

from typing import Any, Mapping

from metrostand.devices import Identity
from metrostand.hooks import DeviceContext
from metrostand.transport.scpi import FLOAT, INT, ScpiLink
from metrostand.transport.serial_line import LineTransport
from metrostand.transport.stage import AXES, AxisReading, PolledRateStage, limits_from_settings

from .emulator import STAT_AT_REST, STAT_INTERLOCK_OPEN, STAT_MOVING


def line_transport(settings: Mapping[str, Any], ctx: DeviceContext) -> LineTransport:
    return LineTransport(settings["url"], ctx, baudrate=settings.get("baudrate", 115200),
                         timeout_s=settings.get("timeout_s", 0.5), retries=settings.get("retries", 2))


class ScpiTurntable(PolledRateStage):
    def __init__(self, settings: Mapping[str, Any], ctx: DeviceContext, transport: LineTransport | None = None):
        numbers = dict(settings.get("axes", {"outer": 1, "middle": 2, "inner": 3}))
        super().__init__(ctx.name, tuple(a for a in AXES if a in numbers), limits_from_settings(settings, AXES),
                         tolerance_deg=settings.get("tolerance_deg", 1e-3), poll_s=settings.get("poll_s", 0.01),
                         stall_s=settings.get("stall_s", 1.0), clock=ctx.clock,
                         rate_tolerance_deg_s=settings.get("rate_tolerance_deg_s", 0.01))
        self.numbers = numbers
        self.io = transport or line_transport(settings, ctx)
        self.link = ScpiLink(self.io, self.name)

    def identify(self) -> Identity:
        return Identity(*self.link.identify())

    def interlock_closed(self, axis: str) -> bool:
        return self.link.exchange(f":interlock? {self.numbers[axis]}", (INT,))[0] == "1"

    def _start(self, axis: str, target_deg: float) -> None:
        n = self.numbers[axis]
        self.link.exchange(f":mode {n},pos;:dem:pos {n},{target_deg:.6f}")

    def _halt(self, axis: str) -> None:
        n = self.numbers[axis]
        self.link.exchange(f":mode:rate {n};:dem:rate {n},0")

    def _start_rate(self, axis: str, rate_deg_s: float) -> None:
        n = self.numbers[axis]
        self.link.exchange(f":mode:rate {n};:dem:rate {n},{rate_deg_s:.6f}")

    def _read_rate(self, axis: str) -> float:
        return float(self.link.exchange(f":read:rate? {self.numbers[axis]}", (FLOAT,))[0])

    def _read(self, axis: str) -> AxisReading:
        n = self.numbers[axis]
        pos, stat = self.link.exchange(f":read:pos? {n};:read:stat? {n}", (FLOAT, INT))
        bits = int(stat)
        return AxisReading(float(pos), bool(bits & STAT_MOVING), bool(bits & STAT_AT_REST),
                           "interlock open" if bits & STAT_INTERLOCK_OPEN else None)

    def close(self) -> None:
        self.io.close()
