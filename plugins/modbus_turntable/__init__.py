"""Modbus turntable (TCP, RTU, RTU over TCP) with the register map in the stand file, and its emulator."""
from __future__ import annotations

from typing import Any

from metrostand.hooks import DeviceContext, DeviceKind, Emulator, hookimpl
from metrostand.replay import REPLAY_FACTORIES
from metrostand.transport.stage import stage_settings_schema

from .regmap import SCHEMA as MAP_SCHEMA

SCHEMA = stage_settings_schema({
    "transport": {"enum": ["tcp", "rtu", "rtu_over_tcp"]},
    "host": {"type": "string"}, "port": {"type": "integer", "minimum": 1, "maximum": 65535},
    "serial_port": {"type": "string", "description": "RTU: serial port, pty or pyserial URL"},
    "baudrate": {"type": "integer", "minimum": 300},
    "register_map": MAP_SCHEMA,
}, [])
SCHEMA["anyOf"] = [{"required": ["host"]}, {"required": ["serial_port"]}, {"required": ["emulator"]}]


def make_turntable(settings: dict[str, Any], ctx: DeviceContext):
    from metrostand.transport.emulation import start_requested_emulator

    from .driver import ModbusTurntable
    from .emulator import ModbusTurntableEmulator

    def start(emu: dict[str, Any]):
        e = ModbusTurntableEmulator({k: settings[k] for k in ("limits", "register_map") if k in settings} | emu)
        return e, e.start(emu.get("listen"))

    settings, emulator = start_requested_emulator(settings, ctx, start)
    stage = ModbusTurntable(settings, ctx)
    stage.emulator = emulator
    return stage


def replay_turntable(settings: dict[str, Any], ctx: DeviceContext, tape: Any):
    """The driver and pymodbus' framer re-parsing the run log's recorded frames (``metrostand replay``)."""
    from metrostand.transport.replaying import ReplayedStage, offline

    from .driver import ModbusTurntable
    from .replay import scripted_client

    stage = ModbusTurntable(offline(settings), ctx, connect=lambda s, trace: scripted_client(s, tape, trace))
    return ReplayedStage(stage, tape, lambda: stage.client.done)


def _serve(listen: str | None, settings: dict[str, Any]) -> None:
    from .emulator import serve

    serve(listen, settings)


@hookimpl
def metrostand_device_kinds() -> list[DeviceKind]:
    return [DeviceKind("turntable", "modbus", make_turntable, SCHEMA,
                       "turntable controller on Modbus TCP/RTU with a configurable register map")]


@hookimpl
def metrostand_emulators() -> list[Emulator]:
    return [Emulator("modbus_turntable", "Modbus turntable (pymodbus server, example register map)", _serve,
                     default_listen="127.0.0.1:5020")]


REPLAY_FACTORIES["turntable/modbus"] = replay_turntable
