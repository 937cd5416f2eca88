"""The simulated IMU ``imu/sim_imu``: an accelerometer and a gyro triad on the stand's turntable.

Contract (docs/adding-a-sensor-type.md §3), also that of any IMU device kind of this plugin:

- ``describe()`` → :data:`CHANNELS`: ``acc`` (3,) float64 m/s² and ``gyr`` (3,) float64 rad/s, columns
  x, y, z of the case frame B (imu.md section 1).
- ``capture(n)`` → one :class:`~metrostand.readings.Reading` of ``n`` samples at ``rate_hz``: ``t_s`` the
  sample times on the stand clock (the first at the clock's time when the capture starts, then every
  1/``rate_hz`` s), ``counter`` the sample number since the device started, ``values`` acc and gyr. The
  capture takes ``n / rate_hz`` s of the stand clock; the table's true state at each sample time comes from
  the stage named ``mounted_on`` (:func:`.source.track_of`), during moves and rate segments too.
- Noise of a capture depends only on (run seed, first counter) and the carried noise state, which
  ``snapshot()``/``restore()`` save, so a resumed run reproduces an uninterrupted one.

Settings (:data:`SETTINGS_SCHEMA`): ``mounted_on``, ``rate_hz``, the hidden ``truth`` (base names) and/or
``truth_seed``, catalogue ``effects``, ``noise``, ``site``, the table's true ``axes``, ``mount_deg``
(see :func:`.source.source_from_settings`).
"""
from __future__ import annotations

from typing import Any

import numpy as np

from metrostand.devices import Identity
from metrostand.errors import UserError
from metrostand.readings import Channel, Reading

VEC3_SCHEMA = {"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3}
_NOISE = {"type": "object", "additionalProperties": False, "properties": {
    "white": {"type": "number", "minimum": 0}, "instability": {"type": "number", "minimum": 0},
    "tau_s": {"type": "number", "exclusiveMinimum": 0}, "random_walk": {"type": "number", "minimum": 0}}}
SITE_SCHEMA = {"type": "object", "additionalProperties": False, "properties": {
    "g_mps2": {"type": "number", "exclusiveMinimum": 0}, "latitude_deg": {"type": "number", "minimum": -90, "maximum": 90},
    "up_T": VEC3_SCHEMA, "north_T": VEC3_SCHEMA}}
AXES_SCHEMA = {"type": "object", "additionalProperties": False, "required": ["outer", "middle", "inner"],
               "properties": {a: VEC3_SCHEMA for a in ("outer", "middle", "inner")}}
SETTINGS_SCHEMA = {"type": "object", "additionalProperties": False, "required": ["mounted_on"], "properties": {
    "mounted_on": {"type": "string"},
    "rate_hz": {"type": "number", "exclusiveMinimum": 0, "maximum": 100000},
    "truth": {"type": "object", "additionalProperties": {"type": "number"}},
    "truth_seed": {"type": "integer", "minimum": 0},
    "effects": {"type": "array", "items": {"type": "object", "required": ["id"], "properties": {"id": {"type": "string"}},
                                           "additionalProperties": {"type": "number"}}},
    "noise": {"type": "object", "additionalProperties": False, "properties": {"acc": _NOISE, "gyr": _NOISE}},
    "site": SITE_SCHEMA, "axes": AXES_SCHEMA, "mount_deg": VEC3_SCHEMA, "serial": {"type": "string"}}}
CHANNELS = [Channel("acc", "<f8", (3,), "m/s^2", ("x", "y", "z"), "specific force output, B frame"),
            Channel("gyr", "<f8", (3,), "rad/s", ("x", "y", "z"), "angular rate output, B frame")]


def default_serial(settings: dict[str, Any]) -> str:
    """``SIM-IMU-`` and 8 hex digits of the hidden truth (``truth``, ``truth_seed``, ``effects``): simulated IMUs of
    different truths never share a serial when the stand names none."""
    import hashlib
    import json

    hidden = {k: settings.get(k) for k in ("truth", "truth_seed", "effects")}
    return "SIM-IMU-" + hashlib.sha256(json.dumps(hidden, sort_keys=True).encode()).hexdigest()[:8].upper()


class SimImu:
    """A :class:`~metrostand.devices.Sensor` (and ``Checkpointable``) driven by :class:`.source.ImuSource`."""

    def __init__(self, settings: dict[str, Any], ctx: Any):
        from .source import source_from_settings

        self.name, self.clock = ctx.name, ctx.clock
        self.stage = ctx.peer(settings["mounted_on"])
        try:
            self.source = source_from_settings(settings)
        except ValueError as exc:
            raise UserError(f"device {ctx.name!r}: settings: {exc}", hint="see the sim_imu settings in docs/imu.md") from None
        self.rate_hz = self.source.rate_hz
        self.frame_period_s = 1.0 / self.rate_hz  # the plan's duration estimate of a capture
        self.seed = ctx.seed or 0
        self.serial = str(settings.get("serial") or default_serial(settings))
        self.counter = 0

    def identify(self) -> Identity:
        return Identity("metrostand", "sim-imu", self.serial, "sim")

    def describe(self) -> list[Channel]:
        return list(CHANNELS)

    def capture(self, n_frames: int) -> list[Reading]:
        t = self.clock.now() + np.arange(n_frames) / self.rate_hz
        rng = np.random.default_rng([self.seed, self.counter])
        acc, gyr = self.source.sample(self.stage, t, rng)
        counter = self.counter + np.arange(n_frames)
        self.counter += n_frames
        self.clock.sleep(n_frames / self.rate_hz)
        return [Reading(t, {"acc": acc, "gyr": gyr}, counter)]

    def snapshot(self) -> dict[str, Any]:
        return {"counter": self.counter, "noise": self.source.state}

    def restore(self, state: dict[str, Any]) -> None:
        self.counter = int(state["counter"])
        self.source.state = {k: [list(map(float, v)) for v in vs] for k, vs in state["noise"].items()}

    def close(self) -> None:
        pass


def make_sim_imu(settings: dict[str, Any], ctx: Any) -> SimImu:
    return SimImu(settings, ctx)
