"""Serial single-star simulator (light source) and its emulator."""
from __future__ import annotations

from typing import Any

from metrostand.hooks import DeviceContext, DeviceKind, ReplayFactory, Emulator, hookimpl
from metrostand.transport.emulation import FAULTS_SCHEMA, LISTEN_SCHEMA, emulator_settings_schema, with_requested_emulator

EMULATOR_SCHEMA = emulator_settings_schema({"faults": FAULTS_SCHEMA, "idn": {"type": "string"}})
SCHEMA = {"type": "object", "additionalProperties": False, "anyOf": [{"required": ["url"]}, {"required": ["emulator"]}],
          "properties": {"kind": {"type": "string"}, "plugin": {"type": "string"},
                         "url": {"type": "string", "description": "serial port, pty path or socket://host:port"},
                         "baudrate": {"type": "integer", "minimum": 300},
                         "timeout_s": {"type": "number", "exclusiveMinimum": 0},
                         "retries": {"type": "integer", "minimum": 0},
                         "emulator": emulator_settings_schema({**EMULATOR_SCHEMA["properties"], "listen": LISTEN_SCHEMA},
                                                              "start the emulator in-process: listen (pty, default: TCP on "
                                                              "loopback), faults, idn")}}


def make_light(settings: dict[str, Any], ctx: DeviceContext):
    from .driver import StarSimulator
    from .emulator import StarSimulatorEmulator

    def start(emu: dict[str, Any]):
        e = StarSimulatorEmulator(emu)
        return e, {"url": e.start(emu.get("listen"))}

    return with_requested_emulator(settings, ctx, start, lambda s, _: StarSimulator(s, ctx))


def replay_light(settings: dict[str, Any], ctx: DeviceContext, tape: Any):
    """The driver re-parsing the run log's recorded bytes (``metrostand replay``)."""
    from metrostand.transport.replaying import ReplayedLight, replayed_line

    from .driver import StarSimulator

    return replayed_line(lambda s, io: StarSimulator(s, ctx, transport=io), ReplayedLight, settings, ctx, tape)


def _serve(listen: str | None, settings: dict[str, Any]) -> None:
    from .emulator import serve

    serve(listen, settings)


@hookimpl
def metrostand_device_kinds() -> list[DeviceKind]:
    return [DeviceKind("light_source", "star_simulator", make_light, SCHEMA, "single-star simulator on a serial line", role="light")]


@hookimpl
def metrostand_emulators() -> list[Emulator]:
    return [Emulator("star_simulator", "single-star simulator light source over TCP (or --listen pty)", _serve,
                     default_listen="127.0.0.1:5026",
                     settings_schema=EMULATOR_SCHEMA)]


@hookimpl
def metrostand_replay_factories() -> list[ReplayFactory]:
    return [ReplayFactory(replay_light, device_kind="light_source/star_simulator")]
