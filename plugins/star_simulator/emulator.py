"""Emulator of the serial single-star simulator (lamp on/off, level 0..1, status query; docs/hardware.md)."""
from __future__ import annotations

from typing import Any, Mapping

from metrostand.transport.emulation import FaultPlan
from metrostand.transport.line_server import serve_line_emulator
from metrostand.transport.scpi import ScpiInstrument


class StarSimulatorEmulator(ScpiInstrument):
    def __init__(self, settings: Mapping[str, Any] | None = None):
        s = dict(settings or {})
        super().__init__(s.get("idn", "Metrostand-emu,STARSIM-1,SS0001,1.0"), FaultPlan(s.get("faults", ())), "starsim-emu")
        self.on = False
        self.level = 0.0

    def command(self, head: str, arg: str) -> str | None:
        if head == ":outp":
            if arg not in ("0", "1"):
                raise ValueError(arg)
            self.on = arg == "1"
        elif head == ":lev":
            level = float(arg)
            if not 0.0 <= level <= 1.0:
                self.error(-222, "Data out of range; level")
            else:
                self.level = level
        elif head == ":outp?":
            return "1" if self.on else "0"
        elif head == ":lev?":
            return f"{self.level:.4f}"
        else:
            return super().command(head, arg)
        return None


def serve(listen: str | None, settings: dict[str, Any]) -> None:
    serve_line_emulator(StarSimulatorEmulator(settings), listen, "star simulator emulator")
