"""Driver of the Kestrel K3 turntable (:mod:`.protocol`) on :class:`~metrostand.transport.stage.PolledRateStage`.

It implements the per-axis operations of the base class (``_start``, ``_read``, ``_halt``, ``_start_rate``,
``_read_rate``) and ``identify`` over a :class:`~metrostand.transport.serial_line.LineTransport` (serial port,
pty or ``socket://``; timeouts, retries and the raw bytes in the run log come with it).
"""
from __future__ import annotations

import re
from typing import Any, Callable, Mapping

from metrostand.devices import Identity
from metrostand.hooks import DeviceContext
from metrostand.status import DeviceError
from metrostand.transport.serial_line import BadReply, LineTransport
from metrostand.transport.stage import AxisReading, PolledRateStage, limits_from_settings

from .protocol import AXIS, ERR_RE, ID_RE, LETTER, POS_RE, RAT_RE


def _parser(pattern: re.Pattern | None) -> Callable[[str], tuple[str | None, Any]]:
    """A reply parser: ``(None, match of pattern)`` (``pattern`` None: the line ``OK``), ``(line, None)`` for an
    ``ERR`` line; anything else is garbled (:class:`BadReply`: the transport retries the request)."""
    def parse(line: str) -> tuple[str | None, Any]:
        if ERR_RE.match(line):
            return line, None
        m = pattern.match(line) if pattern is not None else (line == "OK" or None)
        if m is None:
            raise BadReply(f"expected {pattern.pattern if pattern is not None else 'OK'}")
        return None, m
    return parse


class KestrelTurntable(PolledRateStage):
    """Kestrel K3 three-axis turntable; angles deg, rates deg/s. ``link``: the transport (a replay passes its own)."""

    def __init__(self, name: str, settings: Mapping[str, Any], ctx: DeviceContext, link: LineTransport | None = None):
        axes = tuple(settings.get("axes", tuple(LETTER)))
        super().__init__(name, axes, limits_from_settings(settings, axes), clock=ctx.clock,
                         tolerance_deg=settings.get("tolerance_deg", 1e-3), poll_s=settings.get("poll_s", 0.01),
                         stall_s=settings.get("stall_s", 1.0), rate_tolerance_deg_s=settings.get("rate_tolerance_deg_s", 0.01))
        self.link = link or LineTransport(settings["url"], ctx, baudrate=settings.get("baudrate", 115200),
                                          timeout_s=settings.get("timeout_s", 0.5), retries=settings.get("retries", 2))

    def _ask(self, request: str, pattern: re.Pattern | None = None) -> Any:
        refused, reply = self.link.query(request, _parser(pattern))
        if refused is not None:
            raise DeviceError(self.name, f"{request!r} refused: {refused}")
        return reply

    def identify(self) -> Identity:
        return Identity(*self._ask("ID?", ID_RE).groups())

    def _start(self, axis: str, target_deg: float) -> None:
        self._ask(f"MOV {LETTER[axis]} {target_deg:.6f}")

    def _start_rate(self, axis: str, rate_deg_s: float) -> None:
        self._ask(f"RAT {LETTER[axis]} {rate_deg_s:.6f}")

    def _halt(self, axis: str) -> None:
        self._ask(f"HLT {LETTER[axis]}")

    def _read(self, axis: str) -> AxisReading:
        m = self._ask(f"POS? {LETTER[axis]}", POS_RE)
        if AXIS[m.group(1)] != axis:
            raise DeviceError(self.name, f"asked for axis {axis}, got {m.group(0)!r}")
        flags = m.group(3)
        return AxisReading(float(m.group(2)), "M" in flags, "R" in flags, "interlock open" if "L" in flags else None)

    def _read_rate(self, axis: str) -> float:
        return float(self._ask(f"RAT? {LETTER[axis]}", RAT_RE).group(2))

    def close(self) -> None:
        self.link.close()
