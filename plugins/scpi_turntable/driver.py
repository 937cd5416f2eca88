"""Driver of an SCPI-style three-axis turntable controller (ACUTROL command style; dialect in docs/hardware.md).

Every message ends with ``;*stb?`` so each exchange also returns the status byte; an error bit makes
the driver read ``:syst:err?`` and raise a :class:`DeviceError` with the controller's message.
Replies are parsed strictly (field count and number formats); a garbled reply is retried.
"""
from __future__ import annotations

import re
from typing import Any, Mapping

from metrostand.devices import Identity
from metrostand.hooks import DeviceContext
from metrostand.status import DeviceError
from metrostand.transport.serial_line import BadReply, LineTransport
from metrostand.transport.stage import AXES, AxisReading, PolledStage, limits_from_settings

from .emulator import STAT_AT_REST, STAT_INTERLOCK_OPEN, STAT_MOVING, STB_ERROR_QUEUE

_INT = re.compile(r"^[0-9]{1,3}$")
_FLOAT = re.compile(r"^[-+]?[0-9]+\.[0-9]+$")
_ERR = re.compile(r'^([-+]?[0-9]+),"([^"]*)"$')
_IDN = re.compile(r"^[^,;]+,[^,;]+,[^,;]*,[^,;]*$")


def _fields(line: str, patterns: tuple[re.Pattern, ...]) -> list[str]:
    parts = line.split(";")
    if len(parts) != len(patterns):
        raise BadReply(f"expected {len(patterns)} fields, got {len(parts)}")
    for p, pat in zip(parts, patterns):
        if not pat.match(p):
            raise BadReply(f"field {p!r} does not match {pat.pattern}")
    return parts


def _error(line: str) -> tuple[int, str]:
    m = _ERR.match(line)
    if not m:
        raise BadReply(f"not an error-queue entry: {line!r}")
    return int(m.group(1)), m.group(2)


class ScpiTurntable(PolledStage):
    def __init__(self, settings: Mapping[str, Any], ctx: DeviceContext, transport: LineTransport | None = None):
        numbers = dict(settings.get("axes", {"outer": 1, "middle": 2, "inner": 3}))
        super().__init__(ctx.name, tuple(a for a in AXES if a in numbers), limits_from_settings(settings, AXES),
                         tolerance_deg=settings.get("tolerance_deg", 1e-3), poll_s=settings.get("poll_s", 0.01),
                         stall_s=settings.get("stall_s", 1.0))
        self.numbers = numbers
        self.io = transport or LineTransport(settings["url"], ctx, baudrate=settings.get("baudrate", 115200),
                                             timeout_s=settings.get("timeout_s", 0.5), retries=settings.get("retries", 2))

    def _exchange(self, command: str, patterns: tuple[re.Pattern, ...] = ()) -> list[str]:
        """Send ``command;*stb?``; return the reply fields before the status byte, raise on an error bit."""
        fields = self.io.query(f"{command};*stb?" if command else "*stb?", lambda line: _fields(line, patterns + (_INT,)))
        if int(fields[-1]) & STB_ERROR_QUEUE:
            code, msg = self.io.query(":syst:err?", _error)
            raise DeviceError(self.name, f"controller error {code} \"{msg}\" after {command!r}")
        return fields[:-1]

    def identify(self) -> Identity:
        vendor, model, serial, firmware = self._exchange("*idn?", (_IDN,))[0].split(",")
        return Identity(vendor, model, serial, firmware)

    def interlock_closed(self, axis: str) -> bool:
        return self._exchange(f":interlock? {self.numbers[axis]}", (_INT,))[0] == "1"

    def _start(self, axis: str, target_deg: float) -> None:
        n = self.numbers[axis]
        self._exchange(f":mode {n},pos;:dem:pos {n},{target_deg:.6f}")

    def _halt(self, axis: str) -> None:
        n = self.numbers[axis]
        self._exchange(f":mode:rate {n};:dem:rate {n},0")

    def _read(self, axis: str) -> AxisReading:
        n = self.numbers[axis]
        pos, stat = self._exchange(f":read:pos? {n};:read:stat? {n}", (_FLOAT, _INT))
        bits = int(stat)
        return AxisReading(float(pos), bool(bits & STAT_MOVING), bool(bits & STAT_AT_REST),
                           "interlock open" if bits & STAT_INTERLOCK_OPEN else None)

    def close(self) -> None:
        self.io.close()
