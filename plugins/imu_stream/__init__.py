"""IMU streaming binary frames (UDP or a serial stream), and its emulator: ``imu/serial_imu``, ``metrostand emulate imu``.

The frame is :mod:`.frame` (docs/hardware.md, "IMU frame"), the driver :mod:`.driver`, the emulator
:mod:`.emulator` (the ``imu`` plugin's model and noise at an emulated turntable's true state).
"""
from __future__ import annotations

from typing import Any

from metrostand.hooks import DeviceContext, DeviceKind, Emulator, ReplayFactory, hookimpl

EMULATOR_BLOCK = ("start the emulator in-process: stage (the emulated turntable it is mounted on; without one: angles_deg), "
                  "listen (pty, default: TCP on loopback), rate_hz, faults, seed, counter0, batch_s, acc_lsb, gyr_lsb, serial "
                  "(the serial it reports, default EMU-IMU-0001), and the hidden IMU as the simulated IMU's settings "
                  "(truth, truth_seed, effects, noise, site, axes, mount_deg)")
SCHEMA = {"type": "object", "additionalProperties": False,
          "anyOf": [{"required": ["udp"]}, {"required": ["url"]}, {"required": ["emulator"]}],
          "properties": {"udp": {"type": "string", "description": "host:port to receive datagrams on (one frame each)"},
                         "url": {"type": "string", "description": "serial port, pty or socket://host:port of the stream"},
                         "baudrate": {"type": "integer", "minimum": 300},
                         "rate_hz": {"type": "number", "exclusiveMinimum": 0, "description": "the IMU's sample rate"},
                         "timeout_s": {"type": "number", "exclusiveMinimum": 0},
                         "retries": {"type": "integer", "minimum": 0},
                         "discard_first": {"type": "integer", "minimum": 0},
                         "acc_lsb": {"type": "number", "exclusiveMinimum": 0, "description": "m/s² per count"},
                         "gyr_lsb": {"type": "number", "exclusiveMinimum": 0, "description": "rad/s per count"},
                         "serial": {"type": "string", "description": "the IMU's serial (the stream does not report "
                                    "one); an in-process emulator reports it too (default: its own, EMU-IMU-0001)"},
                         "encoder_latch": {"type": "boolean", "description": "frames carry the table angles latched at "
                                           "each sample: readings get a table_deg channel (default: on with an in-process "
                                           "emulator on a turntable)"},
                         "sync": {"type": "boolean", "description": "each capture asks the IMU to number its samples (a byte "
                                  "stream only; default: on with an in-process emulator)"},
                         "emulator": {"type": "object"}}}  # typed by settings_schema()


def make_imu(settings: dict[str, Any], ctx: DeviceContext) -> Any:
    from metrostand.errors import UserError
    from metrostand.transport.emulation import stand_serial, with_requested_emulator

    from .driver import SerialImu
    from .emulator import make_emulator

    def start(emu: dict[str, Any]) -> tuple[Any, dict[str, Any]]:
        table = getattr(getattr(ctx.peer(emu["stage"]), "emulator", None), "table", None) if "stage" in emu else None
        if "stage" in emu and table is None:
            raise UserError(f"device {ctx.name!r}: emulator.stage {emu['stage']!r} is not an emulated turntable of this stand")
        emu.setdefault("rate_hz", settings.get("rate_hz", 200.0))
        stand_serial(settings, emu, ctx.name)
        try:
            e = make_emulator(emu, table, ctx.clock.now, ctx.seed or 0)
        except ValueError as exc:
            raise UserError(f"device {ctx.name!r}: emulator: {exc}") from None
        return e, e.start(emu.get("listen"), settings.get("udp"))

    latch = "stage" in (settings.get("emulator") or {})

    def make(s: dict[str, Any], emulator: Any) -> SerialImu:
        if emulator is None:
            return SerialImu(s, ctx)
        return SerialImu({"sync": True, "encoder_latch": latch, **s, "serial": emulator.serial}, ctx)

    return with_requested_emulator(settings, ctx, start, make)


def replay_imu(settings: dict[str, Any], ctx: DeviceContext, tape: Any) -> Any:
    """The real frame parser fed the run log's recorded bytes, one recorded read at a time (``metrostand replay``)."""
    from metrostand.transport.replaying import replayed_stream

    from .driver import SerialImu

    latch = settings.get("encoder_latch", "stage" in (settings.get("emulator") or {}))  # as the recorded driver had it
    return replayed_stream(lambda s: SerialImu(s, ctx), settings, tape, encoder_latch=latch)


def _emulator_properties() -> dict[str, Any]:
    """The settings the emulator reads wherever it runs: the simulated IMU's (the hidden IMU) and the stream's own."""
    from metrostand.plugins.imu.device import SETTINGS_SCHEMA
    from metrostand.transport.emulation import ANGLES_SCHEMA, FAULTS_SCHEMA

    own = {k: SCHEMA["properties"][k] for k in ("rate_hz", "acc_lsb", "gyr_lsb", "serial")}
    return {**{k: v for k, v in SETTINGS_SCHEMA["properties"].items() if k != "mounted_on"}, **own,
            "batch_s": {"type": "number", "exclusiveMinimum": 0}, "counter0": {"type": "integer", "minimum": 0},
            "seed": {"type": "integer", "minimum": 0}, "angles_deg": ANGLES_SCHEMA, "faults": FAULTS_SCHEMA}


def settings_schema() -> dict[str, Any]:
    """The device's settings (:data:`SCHEMA`) with its ``emulator:`` block typed: the emulator's settings and the
    in-process keys (``stage``, ``listen``; it streams to the device's ``udp`` when that is given)."""
    from metrostand.transport.emulation import LISTEN_SCHEMA, emulator_settings_schema

    block = emulator_settings_schema({**_emulator_properties(), "stage": {"type": "string"}, "listen": LISTEN_SCHEMA},
                                     EMULATOR_BLOCK)
    return {**SCHEMA, "properties": {**SCHEMA["properties"], "emulator": block}}


def _emulate_schema() -> dict[str, Any]:
    """``metrostand emulate imu --settings``: the emulator's settings and where it streams (``udp_to``)."""
    from metrostand.transport.emulation import emulator_settings_schema

    return emulator_settings_schema({**_emulator_properties(), "udp_to": {"type": "string"}})


def _serve(listen: str | None, settings: dict[str, Any]) -> None:
    from .emulator import serve

    serve(listen, settings)


@hookimpl
def metrostand_device_kinds() -> list[DeviceKind]:
    return [DeviceKind("imu", "serial_imu", make_imu, settings_schema(),
                       "IMU streaming binary frames (sync, counter, time, acc and gyro counts, status, CRC-16) over UDP or a "
                       "serial stream", role="sensor")]


@hookimpl
def metrostand_emulators() -> list[Emulator]:
    return [Emulator("imu", "IMU frame stream over TCP or a pty (--listen pty) or UDP (udp_to); settings: rate_hz, "
                     "angles_deg, faults, seed and the simulated IMU's truth, effects, noise", _serve, default_listen="127.0.0.1:5040",
                     settings_schema=_emulate_schema())]


@hookimpl
def metrostand_replay_factories() -> list[ReplayFactory]:
    return [ReplayFactory(replay_imu, device_kind="imu/serial_imu")]
