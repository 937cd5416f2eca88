"""Star sensor streaming centroid telemetry frames (UDP or serial), and its emulator."""
from __future__ import annotations

from typing import Any

from metrostand.hooks import DeviceContext, DeviceKind, ReplayFactory, Emulator, hookimpl
from metrostand.transport.emulation import ANGLES_SCHEMA, FAULTS_SCHEMA, LISTEN_SCHEMA, emulator_settings_schema, stand_serial, with_requested_emulator

_FOV = {"type": "object", "required": ["id"], "properties": {
    "id": {"type": "integer", "minimum": 0, "maximum": 255},
    **{k: {"type": "number"} for k in ("yaw_deg", "pitch_deg", "roll_deg", "f_mm", "x0_px", "y0_px", "q1", "q2", "p1", "p2")}}}
SENSOR = {"type": "object", "required": ["fovs"], "properties": {
    "pixel_pitch_mm": {"type": "number", "exclusiveMinimum": 0},
    "image_size_px": {"type": "array", "items": {"type": "integer", "minimum": 1}, "minItems": 2, "maxItems": 2},
    "fovs": {"type": "array", "items": _FOV, "minItems": 1},
    "star": {"type": "object", "properties": {"alpha_deg": {"type": "number"}, "beta_deg": {"type": "number"}}},
    "centroid_sigma_px": {"type": "number", "minimum": 0}}}
SCHEMA = {"type": "object", "additionalProperties": False,
          "anyOf": [{"required": ["udp"]}, {"required": ["url"]}, {"required": ["emulator"]}],
          "properties": {"kind": {"type": "string"}, "plugin": {"type": "string"},
                         "udp": {"type": "string", "description": "host:port to receive datagrams on"},
                         "url": {"type": "string", "description": "serial port, pty or socket://host:port of the stream"},
                         "baudrate": {"type": "integer", "minimum": 300},
                         "timeout_s": {"type": "number", "exclusiveMinimum": 0},
                         "retries": {"type": "integer", "minimum": 0},
                         "sync": {"type": "boolean", "description": "each capture asks the sensor to number its frames "
                                  "(a byte stream only; default: on with an in-process emulator, which supports it)"},
                         "serial": {"type": "string", "description": "the sensor's serial (the stream does not report "
                                    "one); an in-process emulator reports it too (default: its own, EMU-MFOV-0001)"},
                         "sensor": SENSOR, "emulator": {"type": "object"}}}  # typed by settings_schema()
EMULATOR_BLOCK = ("start the emulator in-process: rate_hz, faults, stage (peer turntable whose emulated angles it sees; "
                  "without one: angles_deg), light (peer star simulator: dark when off), listen (pty, default: TCP on "
                  "loopback) or udp_to, builtin, truth, effects, centroid_sigma_px, fov_ids, pixel_pitch_mm, image_size_px, "
                  "seed (the hidden truth and effects, as star_sensor/sim_multifov), serial (the serial it reports, "
                  "default EMU-MFOV-0001)")


def _emulator_properties() -> dict[str, Any]:
    """The settings the emulator reads wherever it runs: the stream's own and the hidden scene's, which are the
    simulated sensor's (``star_sensor/sim_multifov``, :func:`.scene.scene_truth`)."""
    from metrostand.plugins.multifov.sim_sensor import SETTINGS_SCHEMA as SIM

    scene = ("builtin", "pixel_pitch_mm", "image_size_px", "fov_ids", "truth", "effects", "centroid_sigma_px", "seed")
    return {**{k: SIM["properties"][k] for k in scene}, "rate_hz": {"type": "number", "exclusiveMinimum": 0},
            "faults": FAULTS_SCHEMA, "serial": {"type": "string"}, "angles_deg": ANGLES_SCHEMA, "udp_to": {"type": "string"}}


def settings_schema() -> dict[str, Any]:
    """The device's settings (:data:`SCHEMA`) with its ``emulator:`` block typed: the emulator's settings and the
    in-process keys (its peers, ``listen``)."""
    peers = {"stage": {"type": "string"}, "light": {"type": "string"}, "listen": LISTEN_SCHEMA}
    block = emulator_settings_schema({**_emulator_properties(), **peers}, EMULATOR_BLOCK)
    return {**SCHEMA, "properties": {**SCHEMA["properties"], "emulator": block}}


def make_sensor(settings: dict[str, Any], ctx: DeviceContext):
    from .driver import TelemetrySensor
    from .emulator import TelemetryEmulator
    from .scene import multifov_scene

    def start(emu: dict[str, Any]):
        stage = ctx.peer(emu["stage"]) if "stage" in emu else None
        table = getattr(getattr(stage, "emulator", None), "table", None)
        fixed = dict(emu.get("angles_deg", {}))
        angles = table.true_angles if table is not None else (lambda: fixed)
        light = getattr(ctx.peer(emu["light"]), "emulator", None) if "light" in emu else None
        lit = (lambda: light.on and light.level > 0) if light is not None else (lambda: True)
        truth = emu if {"truth", "builtin"} & set(emu) or "sensor" not in settings else settings["sensor"]
        stand_serial(settings, emu, ctx.name)
        e = TelemetryEmulator(multifov_scene(truth, angles, ctx.seed, lit), emu)
        return e, e.start(emu.get("listen"), emu.get("udp_to"))

    return with_requested_emulator(settings, ctx, start,
                                   lambda s, emulator: TelemetrySensor({"sync": True, **s, "serial": emulator.serial}
                                                                       if emulator is not None else s, ctx))


def replay_sensor(settings: dict[str, Any], ctx: DeviceContext, tape: Any):
    """The real frame parser fed the run log's recorded bytes, one recorded read at a time (``metrostand replay``)."""
    from metrostand.transport.replaying import replayed_stream

    from .driver import TelemetrySensor

    return replayed_stream(lambda s: TelemetrySensor(s, ctx), settings, tape)


def _serve(listen: str | None, settings: dict[str, Any]) -> None:
    from .emulator import serve

    serve(listen, settings)


@hookimpl
def metrostand_device_kinds() -> list[DeviceKind]:
    return [DeviceKind("star_sensor", "telemetry", make_sensor, settings_schema(),
                       "multi-FOV star sensor streaming centroid frames (sync, counter, time, centroids, CRC-16)", role="sensor")]


@hookimpl
def metrostand_emulators() -> list[Emulator]:
    return [Emulator("telemetry_sensor", "star-sensor telemetry stream over TCP (settings: sensor, angles_deg, rate_hz)",
                     _serve, default_listen="127.0.0.1:5030",
                     settings_schema=emulator_settings_schema({**_emulator_properties(), "sensor": SENSOR}))]


@hookimpl
def metrostand_replay_factories() -> list[ReplayFactory]:
    return [ReplayFactory(replay_sensor, device_kind="star_sensor/telemetry")]
