"""Modbus turntable (TCP, RTU, RTU over TCP) with the register map in the stand file, and its emulator."""
from __future__ import annotations

from typing import Any

from metrostand.hooks import DeviceContext, DeviceKind, ReplayFactory, Emulator, hookimpl
from metrostand.status import DeviceError
from metrostand.transport.emulation import FAULTS_SCHEMA, LISTEN_SCHEMA, TABLE_SETTINGS, emulator_settings_schema, with_requested_emulator
from metrostand.transport.stage import stage_settings_schema

from .regmap import SCHEMA as MAP_SCHEMA

BAUDRATE = {"type": "integer", "minimum": 300}
SCHEMA = stage_settings_schema({
    "transport": {"enum": ["tcp", "rtu", "rtu_over_tcp"]},
    "host": {"type": "string"}, "port": {"type": "integer", "minimum": 1, "maximum": 65535},
    "serial_port": {"type": "string", "description": "RTU: serial port, pty or pyserial URL (the driver's end of the line)"},
    "baudrate": BAUDRATE,
    "register_map": MAP_SCHEMA,
}, [])
SCHEMA["anyOf"] = [{"required": ["host"]}, {"required": ["serial_port"]}, {"required": ["emulator"]}]
SCHEMA["properties"]["emulator"] = emulator_settings_schema({
    "listen": LISTEN_SCHEMA,
    "serial_port": {"type": "string", "description": "the emulator's end of a serial line (a null-modem pair)"},
    "baudrate": BAUDRATE,
    "framer": {"enum": ["socket", "rtu"], "description": "TCP: socket (Modbus TCP) or rtu (RTU over TCP)"},
    **TABLE_SETTINGS, "tolerance_deg": {"type": "number", "exclusiveMinimum": 0},
    "identity": {"type": "object", "additionalProperties": {"type": "string"}},
    "faults": FAULTS_SCHEMA,
    "register_map": MAP_SCHEMA, "limits": SCHEMA["properties"]["limits"],
}, "start the emulator in-process: TCP on `listen` (host:port, default any free port), RTU on its own pty pair "
   "(`listen: pty`, the driver gets the other end) or RTU on `serial_port` (the driver opens the stand's `serial_port`, "
   "the other end of that line)")
_ON_SERIAL = {"anyOf": [{"required": ["serial_port"]}, {"required": ["listen"], "properties": {"listen": {"const": "pty"}}}]}
SCHEMA["allOf"] = [
    {"if": {"required": ["emulator"], "properties": {"emulator": _ON_SERIAL}},  # an emulator on a serial line speaks RTU
     "then": {"required": ["transport"], "properties": {"transport": {"enum": ["rtu"]},
                                                        "emulator": {"properties": {"framer": {"enum": ["rtu"]}}}}}},
    {"if": {"required": ["emulator"], "properties": {"emulator": {"required": ["serial_port"]}}},  # the driver's end
     "then": {"required": ["serial_port"]}},
    {"if": {"required": ["emulator", "serial_port"]},  # the driver's end is given: no pty pair to hand it one
     "then": {"properties": {"emulator": {"properties": {"listen": {
         "not": {"const": "pty"},
         "errorMessage": "'pty' makes a pty pair and hands the driver its far end, but this stand already names the "
                         "driver's serial_port: give the emulator its own serial_port instead"}}}}}},
]


def make_turntable(settings: dict[str, Any], ctx: DeviceContext):
    from .driver import ModbusTurntable
    from .emulator import ModbusTurntableEmulator

    def start(emu: dict[str, Any]):
        e = ModbusTurntableEmulator({k: settings[k] for k in ("limits", "register_map") if k in settings} | emu)
        try:
            return e, e.start(emu.get("listen"), emu.get("serial_port"))
        except RuntimeError as exc:  # a port that does not open, a TCP port in use
            raise DeviceError(ctx.name, str(exc)) from None

    return with_requested_emulator(settings, ctx, start, lambda s, _: ModbusTurntable(s, ctx))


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
                       "turntable controller on Modbus TCP/RTU with a configurable register map", role="stage")]


@hookimpl
def metrostand_emulators() -> list[Emulator]:
    return [Emulator("modbus_turntable", "Modbus turntable (pymodbus server, example register map; --listen pty: RTU "
                     "on a pty pair; settings serial_port: RTU on that port)", _serve,
                     default_listen="127.0.0.1:5020", settings_schema=emulator_settings_schema(SCHEMA["properties"]["emulator"]["properties"]))]


@hookimpl
def metrostand_replay_factories() -> list[ReplayFactory]:
    return [ReplayFactory(replay_turntable, device_kind="turntable/modbus")]
