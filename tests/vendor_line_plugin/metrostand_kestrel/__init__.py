"""Kestrel K3 turntables for metrostand (a third-party hardware plugin).

Device kind ``turntable/kestrel`` (role ``stage``), emulator ``kestrel`` (``metrostand emulate kestrel``, or an
``emulator:`` block in the stand file), a byte-level replay factory (the driver re-parses the recorded bytes);
``tests/test_conformance_kestrel.py`` runs the conformance kit against it.
"""
from __future__ import annotations

from typing import Any

from metrostand.hooks import DeviceContext, DeviceKind, Emulator, ReplayFactory, hookimpl
from metrostand.transport.stage import stage_settings_schema

SETTINGS_SCHEMA = stage_settings_schema({
    "url": {"type": "string", "description": "serial port, pty or socket://host:port"},
    "baudrate": {"type": "integer", "minimum": 1},
    "axes": {"type": "array", "items": {"enum": ["outer", "middle", "inner"]}, "minItems": 1, "uniqueItems": True},
}, [])
SETTINGS_SCHEMA["anyOf"] = [{"required": ["url"]}, {"required": ["emulator"]}]


def make(settings: dict[str, Any], ctx: DeviceContext) -> Any:
    """The driver on ``settings["url"]``, or on an emulator its ``emulator:`` block starts (stopped with the stand)."""
    from metrostand.transport.emulation import with_requested_emulator

    from .driver import KestrelTurntable
    from .emulator import start_emulator

    return with_requested_emulator(settings, ctx, start_emulator, lambda s, _: KestrelTurntable(ctx.name, s, ctx))


def replay(settings: dict[str, Any], ctx: DeviceContext, tape: Any) -> Any:
    """The real driver on the recorded bytes (``metrostand replay``)."""
    from metrostand.transport.replaying import ReplayedStage, replayed_line

    from .driver import KestrelTurntable

    return replayed_line(lambda s, io: KestrelTurntable(ctx.name, s, ctx, link=io), ReplayedStage, settings, ctx, tape)


def _serve(listen: str | None, settings: dict[str, Any]) -> None:
    from .emulator import serve

    serve(listen, settings)


@hookimpl
def metrostand_device_kinds() -> list[DeviceKind]:
    return [DeviceKind("turntable", "kestrel", make, SETTINGS_SCHEMA, "Kestrel K3 turntable (Kestrel line protocol)", role="stage")]


@hookimpl
def metrostand_emulators() -> list[Emulator]:
    return [Emulator("kestrel", "Kestrel K3 turntable controller (line protocol over TCP or --listen pty)", _serve, "127.0.0.1:5080")]


@hookimpl
def metrostand_replay_factories() -> list[ReplayFactory]:
    return [ReplayFactory(replay, device_kind="turntable/kestrel", description="Kestrel K3 on its recorded bytes")]
