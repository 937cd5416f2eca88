"""CANopen CiA 402 turntable (one drive node per axis, canopen over python-can) and its in-process emulator."""
from __future__ import annotations

import itertools
from typing import Any

from metrostand.hooks import DeviceContext, DeviceKind, ReplayFactory, hookimpl
from metrostand.transport.emulation import TABLE_SETTINGS, emulator_settings_schema, with_requested_emulator
from metrostand.transport.stage import stage_settings_schema

SCHEMA = stage_settings_schema({
    "interface": {"type": "string", "description": "python-can interface: virtual, socketcan, ..."},
    "channel": {"type": "string", "description": "python-can channel (virtual: any shared name; socketcan: can0)"},
    "bitrate": {"type": "integer", "minimum": 10000},
    "nodes": {"type": "object", "description": "CANopen node id of each axis' drive", "additionalProperties": False,
              "properties": {a: {"type": "integer", "minimum": 1, "maximum": 127} for a in ("outer", "middle", "inner")}},
    "counts_per_deg": {"type": "integer", "minimum": 1},
}, [])
SCHEMA["anyOf"] = [{"required": ["channel"]}, {"required": ["emulator"]}]
SCHEMA["properties"]["emulator"] = emulator_settings_schema(
    {**TABLE_SETTINGS, **{k: SCHEMA["properties"][k] for k in ("interface", "channel", "nodes", "counts_per_deg", "limits")}},
    "start the emulator in-process, its drives on the stand's bus (default: a virtual bus of its own): speed, settle_s, "
    "rate_noise_deg_s, faults; interface, channel, nodes, counts_per_deg, limits default to the stand's")


_buses = itertools.count()  # each in-process emulator on its own virtual bus


def make_turntable(settings: dict[str, Any], ctx: DeviceContext):
    from .driver import CanopenTurntable
    from .emulator import CanopenTurntableEmulator

    def start(emu: dict[str, Any]):
        keys = ("limits", "nodes", "counts_per_deg", "interface")
        e = CanopenTurntableEmulator({k: settings[k] for k in keys if k in settings} | {"channel": settings.get("channel", f"emu-{ctx.name}-{next(_buses)}")} | emu)
        return e, e.start()

    return with_requested_emulator(settings, ctx, start, lambda s, _: CanopenTurntable(s, ctx))


def replay_turntable(settings: dict[str, Any], ctx: DeviceContext, tape: Any):
    """The driver and canopen's SDO client re-parsing the run log's recorded CAN frames (``metrostand replay``)."""
    from metrostand.transport.replaying import ReplayedStage, offline

    from .driver import CanopenTurntable
    from .replay import scripted_network

    network = scripted_network(tape)
    return ReplayedStage(CanopenTurntable(offline(settings), ctx, network=network), tape, lambda: network.done)


@hookimpl
def metrostand_device_kinds() -> list[DeviceKind]:
    return [DeviceKind("turntable", "canopen", make_turntable, SCHEMA,
                       "CiA 402 drives (one node per axis) in profile position mode over CANopen", role="stage")]


@hookimpl
def metrostand_replay_factories() -> list[ReplayFactory]:
    return [ReplayFactory(replay_turntable, device_kind="turntable/canopen")]
