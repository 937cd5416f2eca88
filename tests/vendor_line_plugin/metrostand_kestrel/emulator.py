"""Emulator of the Kestrel K3 controller: :mod:`.protocol` on an :class:`EmulatedTable`, served by a
:class:`LineServer` over TCP (``socket://``) or a pty, with the fault kinds of ``metrostand.transport.emulation``."""
from __future__ import annotations

from typing import Any, Mapping

from metrostand.devices import AxisLimits
from metrostand.transport.emulation import EmulatedTable
from metrostand.transport.line_server import LineServer

from .protocol import AXIS, LETTER

IDENTITY = "ID Kestrel,K3,K3-0007,2.1"


class KestrelEmulator:
    """Settings: ``speed`` (times wall time), ``settle_s``, ``limits`` {axis: AxisLimits fields}, ``faults`` (a schedule)."""

    def __init__(self, settings: Mapping[str, Any] | None = None):
        s = dict(settings or {})
        limits = {a: AxisLimits(**v) for a, v in s.get("limits", {}).items()}
        self.table = EmulatedTable(tuple(LETTER), speed=s.get("speed", 1.0), limits=limits or None,
                                   settle_s=s.get("settle_s", 0.2), schedule=s.get("faults", ()))
        self.faults = self.table.faults
        self.server = LineServer(self.handle, self.faults, name="kestrel-emulator")

    def start(self, listen: str | None = None) -> str:
        """Serve on ``listen`` (``host:port``, ``pty``; None: any free TCP port); returns the driver's url."""
        return self.server.start(listen)

    def stop(self) -> None:
        self.server.stop()

    def handle(self, line: str, protocol_error: bool = False) -> str:
        """The reply to one request line (``protocol_error``: refuse it, as the injected fault asks)."""
        if protocol_error:
            return "ERR 99 injected protocol error"
        head, *args = line.split() or [""]
        if head == "ID?":
            return IDENTITY
        if not args or args[0] not in AXIS:
            return f"ERR 11 unknown axis in {line!r}"
        axis, t = AXIS[args[0]], self.table
        if head == "POS?":
            moving, at_rest = t.status(axis)
            flags = ("M" if moving else "") + ("R" if at_rest else "") + ("" if t.interlock_closed else "L")
            return f"POS {args[0]} {t.position(axis):.6f} {flags or '-'}"
        if head == "RAT?":
            return f"RAT {args[0]} {t.rate(axis):.6f}"
        if head == "HLT":
            t.stop(axis)
            return "OK"
        if head in ("MOV", "RAT") and len(args) == 2:
            try:
                value = float(args[1])
            except ValueError:
                return f"ERR 12 bad number {args[1]!r}"
            why = t.move(axis, value) if head == "MOV" else t.spin(axis, value)
            return "OK" if why is None else f"ERR 20 {why}"
        return f"ERR 13 unknown request {line!r}"


def start_emulator(settings: dict[str, Any]) -> tuple[KestrelEmulator, dict[str, Any]]:
    """The ``emulator:`` block of a stand (``with_requested_emulator``): the started emulator and the driver's connection."""
    emu = KestrelEmulator(settings)
    return emu, {"url": emu.start(settings.get("listen"))}


def serve(listen: str | None, settings: dict[str, Any]) -> None:
    """``metrostand emulate kestrel``: serve in the foreground until Ctrl-C."""
    from metrostand.transport.line_server import serve_line_emulator

    serve_line_emulator(KestrelEmulator(settings), listen, "Kestrel K3 emulator")
