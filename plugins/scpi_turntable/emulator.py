"""Emulator of the SCPI-style three-axis turntable controller (dialect: docs/hardware.md).

Serves over TCP (``socket://``) or a pty through :class:`~metrostand.transport.line_server.LineServer`;
the axes move on :class:`~metrostand.kinematics.AxisKinematics` (run ``speed`` times faster than wall time).

Rate mode (``:mode:rate N;:dem:rate N,R``): the axis ramps to R deg/s and holds it; ``:read:rate? N``
reports the true rate plus the table's uniform noise (``rate_noise_deg_s``, default 0) with 6 decimals:
stated accuracy ``rate_accuracy_deg_s`` = ±(``rate_noise_deg_s`` + 5e-7) deg/s. A rate above the axis'
``max_rate_deg_s`` is refused with ``-222``, any rate while the interlock is open with ``-221``.
"""
from __future__ import annotations

from typing import Any, Mapping

from metrostand.devices import AxisLimits
from metrostand.transport.emulation import EmulatedTable
from metrostand.transport.line_server import serve_line_emulator
from metrostand.transport.scpi import ScpiInstrument

STAT_MOVING, STAT_AT_REST, STAT_INTERLOCK_OPEN = 1, 2, 4


class ScpiTurntableEmulator(ScpiInstrument):
    """One controller: axes 1..3 are outer, middle, inner."""

    def __init__(self, settings: Mapping[str, Any] | None = None):
        s = dict(settings or {})
        limits = {a: AxisLimits(**v) for a, v in s.get("limits", {}).items()}
        self.table = EmulatedTable(speed=s.get("speed", 1.0), limits=limits, settle_s=s.get("settle_s", 0.2),
                                   schedule=s.get("faults", ()), rate_noise_deg_s=s.get("rate_noise_deg_s", 0.0))
        self.rate_accuracy_deg_s = self.table.rate_accuracy_deg_s + 5e-7  # the reply's 6 decimals
        super().__init__(s.get("idn", "Acutronic-emu,ACT3000-EMU,SN0001,1.0"), self.table.faults, "scpi-emu")
        self.number = {i + 1: a for i, a in enumerate(self.table.names)}
        self.mode = {a: "pos" for a in self.table.names}

    def command(self, head: str, arg: str) -> str | None:
        t = self.table
        num, _, value = arg.partition(",")
        axis = self.number.get(int(num)) if num.strip().isdigit() else None
        if axis is None:
            self.error(-222, "Data out of range; axis")
            return None
        value = value.strip()
        if head == ":mode":
            if value not in ("pos", "rate"):
                raise ValueError(value)
            self.mode[axis] = value
        elif head == ":mode:rate":
            self.mode[axis] = "rate"
        elif head == ":dem:pos":
            why = "axis not in position mode" if self.mode[axis] != "pos" else t.move(axis, float(value))
            if why:
                self.error(-221, f"Settings conflict; {why}")
        elif head == ":dem:rate":
            rate = float(value)
            if self.mode[axis] != "rate":
                self.error(-221, "Settings conflict; axis not in rate mode")
            elif rate == 0.0:
                t.stop(axis)
            elif why := t.spin(axis, rate):
                self.error(-221 if "interlock" in why else -222, f"{'Settings conflict' if 'interlock' in why else 'Data out of range'}; {why}")
        elif head == ":read:rate?":
            return f"{t.rate(axis):.6f}"
        elif head == ":read:pos?":
            return f"{t.position(axis):.6f}"
        elif head == ":read:stat?":
            moving, at_rest = t.status(axis)
            return str(STAT_MOVING * moving | STAT_AT_REST * at_rest | STAT_INTERLOCK_OPEN * (not t.interlock_closed))
        elif head == ":interlock?":
            return "1" if t.interlock_closed else "0"
        else:
            return super().command(head, arg)
        return None


def serve(listen: str | None, settings: dict[str, Any]) -> None:
    serve_line_emulator(ScpiTurntableEmulator(settings), listen, "SCPI turntable emulator")
