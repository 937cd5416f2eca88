"""SCPI-style serial three-axis turntable (ACUTROL command style) and its emulator."""
from __future__ import annotations

from typing import Any

from metrostand.hooks import DeviceContext, DeviceKind, ReplayFactory, Emulator, hookimpl
from metrostand.transport.emulation import LISTEN_SCHEMA, TABLE_SETTINGS, emulator_settings_schema, with_requested_emulator
from metrostand.transport.stage import stage_settings_schema

SCHEMA = stage_settings_schema({
    "url": {"type": "string", "description": "serial port, pty path or pyserial URL such as socket://host:port"},
    "baudrate": {"type": "integer", "minimum": 300},
    "axes": {"type": "object", "description": "controller axis number of each stage axis",
             "additionalProperties": False,
             "properties": {a: {"type": "integer", "minimum": 1, "maximum": 3} for a in ("outer", "middle", "inner")}},
}, [])
SCHEMA["anyOf"] = [{"required": ["url"]}, {"required": ["emulator"]}]
EMULATOR_SCHEMA = emulator_settings_schema({**TABLE_SETTINGS, "limits": SCHEMA["properties"]["limits"], "idn": {"type": "string"}})
SCHEMA["properties"]["emulator"] = emulator_settings_schema(
    {**EMULATOR_SCHEMA["properties"], "listen": LISTEN_SCHEMA},
    "start the emulator in-process: listen (pty, default: TCP on loopback), speed, settle_s, rate_noise_deg_s, faults, "
    "idn, limits (default: the stand's)")


def make_turntable(settings: dict[str, Any], ctx: DeviceContext):
    from .driver import ScpiTurntable
    from .emulator import ScpiTurntableEmulator

    def start(emu: dict[str, Any]):
        e = ScpiTurntableEmulator({"limits": settings.get("limits", {}), **emu})
        return e, {"url": e.start(emu.get("listen"))}

    return with_requested_emulator(settings, ctx, start, lambda s, _: ScpiTurntable(s, ctx))


def replay_turntable(settings: dict[str, Any], ctx: DeviceContext, tape: Any):
    """The driver re-parsing the run log's recorded bytes (``metrostand replay``)."""
    from metrostand.transport.replaying import ReplayedStage, replayed_line

    from .driver import ScpiTurntable

    return replayed_line(lambda s, io: ScpiTurntable(s, ctx, transport=io), ReplayedStage, settings, ctx, tape)


def _serve(listen: str | None, settings: dict[str, Any]) -> None:
    from .emulator import serve

    serve(listen, settings)


@hookimpl
def metrostand_device_kinds() -> list[DeviceKind]:
    return [DeviceKind("turntable", "scpi", make_turntable, SCHEMA,
                       "three-axis turntable controller speaking SCPI (ACUTROL style) over serial, pty or socket://", role="stage")]


@hookimpl
def metrostand_emulators() -> list[Emulator]:
    return [Emulator("scpi_turntable", "SCPI three-axis turntable controller over TCP (or --listen pty)", _serve,
                     default_listen="127.0.0.1:5025", settings_schema=EMULATOR_SCHEMA)]


@hookimpl
def metrostand_replay_factories() -> list[ReplayFactory]:
    return [ReplayFactory(replay_turntable, device_kind="turntable/scpi")]
