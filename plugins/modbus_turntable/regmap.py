"""Register map of a Modbus turntable, as given in the stand file (documented example: docs/hardware.md).

Per axis: the target and the actual position as signed 32-bit values (two registers, ``scale`` counts
per degree), motion started and stopped either by a command register or by two coils, and a status
register with bit numbers for moving, in-position, fault and (optionally) interlock open. ``base: 1``
means the map's addresses are 1-based (Modicon numbering) and 1 is subtracted on the wire;
``word_order: big`` puts the high word first. An axis with a rate mode has a ``rate`` block: the 32-bit
demanded rate (holding) and actual rate (``scale`` counts per deg/s) and the command register's value
that runs the axis at the demanded rate (the ``stop`` value ramps it down to rest).
"""
from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import Any, Mapping


@dataclass(frozen=True)
class AxisMap:
    target: int  # holding register (wire address) of the 32-bit target
    target_scale: float
    actual: int
    actual_scale: float
    actual_table: str  # "holding" | "input"
    status: int
    status_table: str
    moving_bit: int
    in_position_bit: int
    fault_bit: int
    interlock_bit: int | None
    command: int | None  # command register; or coils below
    start_value: int
    stop_value: int
    start_coil: int | None
    stop_coil: int | None
    rate_target: int | None = None  # holding register of the 32-bit demanded rate; None: no rate mode
    rate_target_scale: float = 1.0  # counts per deg/s
    rate_actual: int | None = None
    rate_actual_scale: float = 1.0
    rate_actual_table: str = "holding"
    rate_value: int = 0  # command register value: run at the demanded rate


@dataclass(frozen=True)
class RegisterMap:
    device_id: int
    word_order: str
    axes: dict[str, AxisMap]

    def to_registers(self, value: int) -> list[int]:
        hi, lo = struct.unpack(">HH", struct.pack(">i", int(value)))
        return [hi, lo] if self.word_order == "big" else [lo, hi]

    def from_registers(self, regs: list[int]) -> int:
        hi, lo = (regs[0], regs[1]) if self.word_order == "big" else (regs[1], regs[0])
        return struct.unpack(">i", struct.pack(">HH", hi, lo))[0]


EXAMPLE_MAP: dict[str, Any] = {
    "device_id": 1, "base": 0, "word_order": "big",
    "axes": {name: {
        "target": {"address": 100 * k, "scale": 100000},
        "actual": {"address": 100 * k, "scale": 100000, "table": "input"},
        "command": {"address": 100 * k + 2, "start": 1, "stop": 2},
        "status": {"address": 100 * k + 2, "table": "input", "moving": 0, "in_position": 1, "fault": 2, "interlock": 3},
        "rate": {"target": {"address": 100 * k + 10, "scale": 1000},
                 "actual": {"address": 100 * k + 10, "scale": 1000, "table": "input"}, "start": 3},
    } for k, name in ((1, "outer"), (2, "middle"), (3, "inner"))},
}

_REG = {"type": "object", "required": ["address"], "additionalProperties": False,
        "properties": {"address": {"type": "integer", "minimum": 0, "maximum": 65535},
                       "scale": {"type": "number", "exclusiveMinimum": 0, "description": "counts per degree"},
                       "table": {"enum": ["holding", "input"]}}}
_BIT = {"type": "integer", "minimum": 0, "maximum": 15}
SCHEMA: dict[str, Any] = {
    "type": "object", "required": ["axes"], "additionalProperties": False,
    "properties": {
        "device_id": {"type": "integer", "minimum": 0, "maximum": 247},
        "base": {"enum": [0, 1], "description": "1: addresses below are 1-based"},
        "word_order": {"enum": ["big", "little"]},
        "axes": {"type": "object", "minProperties": 1, "additionalProperties": False, "properties": {
            a: {"type": "object", "required": ["target", "actual", "status"], "additionalProperties": False,
                "oneOf": [{"required": ["command"]}, {"required": ["coils"]}], "dependentRequired": {"rate": ["command"]},
                "properties": {
                    "target": _REG, "actual": _REG,
                    "command": {"type": "object", "required": ["address", "start", "stop"], "additionalProperties": False,
                                "properties": {"address": {"type": "integer", "minimum": 0}, "start": {"type": "integer"}, "stop": {"type": "integer"}}},
                    "coils": {"type": "object", "required": ["start", "stop"], "additionalProperties": False,
                              "properties": {"start": {"type": "integer", "minimum": 0}, "stop": {"type": "integer", "minimum": 0}}},
                    "status": {"type": "object", "required": ["address", "moving", "in_position", "fault"], "additionalProperties": False,
                               "properties": {"address": {"type": "integer", "minimum": 0}, "table": {"enum": ["holding", "input"]},
                                              "moving": _BIT, "in_position": _BIT, "fault": _BIT, "interlock": _BIT}},
                    "rate": {"type": "object", "required": ["target", "actual", "start"], "additionalProperties": False,
                             "description": "rate mode: demanded and actual rate (scale: counts per deg/s), command value that starts it",
                             "properties": {"target": _REG, "actual": _REG, "start": {"type": "integer"}}},
                }} for a in ("outer", "middle", "inner")}},
    },
}


def _rate_block(r: Mapping[str, Any] | None, off: int) -> dict[str, Any]:
    if r is None:
        return {}
    return {"rate_target": r["target"]["address"] - off, "rate_target_scale": float(r["target"].get("scale", 1.0)),
            "rate_actual": r["actual"]["address"] - off, "rate_actual_scale": float(r["actual"].get("scale", 1.0)),
            "rate_actual_table": r["actual"].get("table", "holding"), "rate_value": int(r["start"])}


def parse_map(m: Mapping[str, Any]) -> RegisterMap:
    off = int(m.get("base", 0))
    axes = {}
    for name, a in m["axes"].items():
        cmd, coils, st = a.get("command"), a.get("coils"), a["status"]
        axes[name] = AxisMap(
            target=a["target"]["address"] - off, target_scale=float(a["target"].get("scale", 1.0)),
            actual=a["actual"]["address"] - off, actual_scale=float(a["actual"].get("scale", 1.0)),
            actual_table=a["actual"].get("table", "holding"),
            status=st["address"] - off, status_table=st.get("table", "holding"),
            moving_bit=st["moving"], in_position_bit=st["in_position"], fault_bit=st["fault"], interlock_bit=st.get("interlock"),
            command=None if cmd is None else cmd["address"] - off,
            start_value=cmd["start"] if cmd else 0, stop_value=cmd["stop"] if cmd else 0,
            start_coil=None if coils is None else coils["start"] - off, stop_coil=None if coils is None else coils["stop"] - off,
            **_rate_block(a.get("rate"), off))
    return RegisterMap(int(m.get("device_id", 1)), m.get("word_order", "big"), axes)
