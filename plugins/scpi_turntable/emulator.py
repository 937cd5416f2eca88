"""Emulator of the SCPI-style three-axis turntable controller (dialect: docs/hardware.md).

Serves over TCP (``socket://``) or a pty through :class:`~metrostand.transport.line_server.LineServer`;
the axes move on :class:`~metrostand.kinematics.AxisKinematics` (run ``speed`` times faster than wall time).
"""
from __future__ import annotations

import re
from typing import Any, Mapping

from metrostand.devices import AxisLimits
from metrostand.transport.emulation import EmulatedTable
from metrostand.transport.line_server import LineServer

STB_ERROR_QUEUE = 4  # IEEE 488.2 status byte bit 2: error/event queue not empty
STAT_MOVING, STAT_AT_REST, STAT_INTERLOCK_OPEN = 1, 2, 4

_CMD = re.compile(r"^(\*?[:a-z?]+)\s*(.*)$")


class ScpiTurntableEmulator:
    """One controller: axes 1..3 are outer, middle, inner; replies per docs/hardware.md."""

    def __init__(self, settings: Mapping[str, Any] | None = None):
        s = dict(settings or {})
        limits = {a: AxisLimits(**v) for a, v in s.get("limits", {}).items()}
        self.table = EmulatedTable(speed=s.get("speed", 1.0), limits=limits, settle_s=s.get("settle_s", 0.2),
                                   schedule=s.get("faults", ()))
        self.number = {i + 1: a for i, a in enumerate(self.table.names)}
        self.idn = s.get("idn", "Acutronic-emu,ACT3000-EMU,SN0001,1.0")
        self.mode = {a: "pos" for a in self.table.names}
        self.errors: list[str] = []
        self.server = LineServer(self.handle, self.table.faults, name="scpi-emu")

    # -- protocol --------------------------------------------------------------------------------
    def handle(self, line: str, protocol_error: bool = False) -> str | None:
        if protocol_error:
            self.errors.append('-310,"System error; injected fault"')
        replies = [r for part in line.split(";") if part.strip() and (r := self._one(part.strip().lower())) is not None]
        return ";".join(replies) if replies else None

    def _stb(self) -> int:
        return STB_ERROR_QUEUE if self.errors else 0

    def _axis(self, arg: str) -> str | None:
        try:
            return self.number[int(arg.split(",")[0])]
        except (ValueError, KeyError):
            self.errors.append('-222,"Data out of range; axis"')
            return None

    def _one(self, cmd: str) -> str | None:
        m = _CMD.match(cmd)
        if not m:
            self.errors.append('-102,"Syntax error"')
            return None
        head, arg = m.group(1), m.group(2).strip()
        t = self.table
        if head == "*idn?":
            return self.idn
        if head == "*stb?":
            return str(self._stb())
        if head == "*cls":
            self.errors.clear()
            return None
        if head == ":syst:err?":
            return self.errors.pop(0) if self.errors else '0,"No error"'
        if head == ":emu:fault":
            kind, *rest = [x.strip() for x in arg.split(",")]
            count = None if rest and rest[0] == "inf" else int(rest[0]) if rest else 1
            t.faults.inject(kind, count, int(rest[1]) if len(rest) > 1 else 0)
            return None
        if head == ":emu:clear":
            t.faults.clear()
            return None
        axis = self._axis(arg)
        if axis is None:
            return None
        value = arg.split(",")[1].strip() if "," in arg else ""
        if head == ":mode":
            if value not in ("pos", "rate"):
                self.errors.append('-224,"Illegal parameter value; mode"')
            else:
                self.mode[axis] = value
        elif head == ":mode:rate":
            self.mode[axis] = "rate"
        elif head == ":dem:pos":
            if self.mode[axis] != "pos":
                self.errors.append('-221,"Settings conflict; axis not in position mode"')
                return None
            why = t.move(axis, float(value))
            if why:
                self.errors.append(f'-221,"Settings conflict; {why}"')
        elif head == ":dem:rate":
            if self.mode[axis] != "rate" or float(value) != 0.0:
                self.errors.append('-221,"Settings conflict; only rate 0 (stop) in rate mode"')
            else:
                t.stop(axis)
        elif head == ":read:pos?":
            return f"{t.position(axis):.6f}"
        elif head == ":read:stat?":
            moving, at_rest = t.status(axis)
            return str(STAT_MOVING * moving | STAT_AT_REST * at_rest | STAT_INTERLOCK_OPEN * (not t.interlock_closed))
        elif head == ":interlock?":
            return "1" if t.interlock_closed else "0"
        else:
            self.errors.append(f'-113,"Undefined header; {head}"')
        return None

    # -- running ---------------------------------------------------------------------------------
    def start(self, listen: str | None = None) -> str:
        """Serve over TCP (``listen`` = host:port, or ``pty`` for a pty); returns the driver's URL."""
        return self.server.start_pty() if listen == "pty" else self.server.start_tcp(listen)

    def stop(self) -> None:
        self.server.stop()


def serve(listen: str | None, settings: dict[str, Any]) -> None:
    emu = ScpiTurntableEmulator(settings)
    print(f"SCPI turntable emulator at {emu.start(listen)} (Ctrl-C to stop)", flush=True)
    emu.server.serve_forever()
