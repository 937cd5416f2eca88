"""Simulated three-axis turntable: one :class:`AxisKinematics` per axis on the stand's clock.

Angles in deg, rates in deg/s. On a :class:`SimClock` waiting for a move advances the clock to the
moment the last axis has settled, so moves and settles cost no wall time. It is a
:class:`~metrostand.devices.RateStage` on every axis: a rate ramps at the axis' ``max_accel_deg_s2``
(trapezoidal: ramp, constant rate, ramp down to rest on a rate stop); the rate it reports is the
kinematics' true rate (exact: stated accuracy 0 deg/s). It latches: ``position_at(t)`` gives the encoder readings at a past time
``t`` of the present motion (:class:`~metrostand.devices.LatchingStage`).
"""
from __future__ import annotations

from typing import Any, Mapping, Sequence

from metrostand.clock import Clock
from metrostand.devices import AxisLimits, Identity
from metrostand.hooks import DeviceContext
from metrostand.kinematics import AxisKinematics
from metrostand.status import DeviceError, Status, StatusTimeout

AXES = ("outer", "middle", "inner")
_AXIS_SCHEMA = {
    "type": "object",
    "additionalProperties": False,
    "properties": {k: {"type": "number"} for k in
                   ("min_deg", "max_deg", "max_rate_deg_s", "max_accel_deg_s2", "settle_s", "encoder_resolution_deg", "position_deg")},
}
_LIMIT_KEYS = ("min_deg", "max_deg", "max_rate_deg_s", "max_accel_deg_s2")
SETTINGS_SCHEMA = {
    "type": "object",
    "additionalProperties": False,
    "properties": {
        "axes": {"type": "object", "additionalProperties": False, "properties": {a: _AXIS_SCHEMA for a in AXES}},
        "on_target_tolerance_deg": {"type": "number", "minimum": 0},
        "serial": {"type": "string"},
    },
}


def axis_limits(settings: Mapping[str, Any]) -> dict[str, AxisLimits]:
    """Each axis' limits from the settings' ``axes`` block (deg, deg/s, deg/s²; ``AxisLimits``' defaults where absent):
    the table's own, and what ``validate`` checks a procedure against before building it."""
    cfg = settings.get("axes", {})
    return {axis: AxisLimits(**{k: v for k, v in cfg.get(axis, {}).items() if k in _LIMIT_KEYS}) for axis in AXES}


def wait_until(clock: Clock, t: float, timeout: float | None, name: str) -> None:
    """Let ``clock`` reach time ``t`` (advance a simulated clock, sleep a wall clock)."""
    now = clock.now()
    if timeout is not None and t - now > timeout:
        clock.sleep(timeout)
        raise StatusTimeout(name, f"move not settled within {timeout} s")
    advance = getattr(clock, "advance_to", None)
    if advance is not None:
        advance(t)
    else:
        clock.sleep(t - now)


class SimTurntable:
    """A :class:`metrostand.devices.RotaryStage` (and ``Checkpointable``) on simulated kinematics."""

    def __init__(self, name: str, clock: Clock, settings: Mapping[str, Any]):
        self.name = name
        self.clock = clock
        self.axes = AXES
        cfg = settings.get("axes", {})
        self.limits = axis_limits(settings)
        self._kin: dict[str, AxisKinematics] = {}
        for axis in AXES:
            a = cfg.get(axis, {})
            self._kin[axis] = AxisKinematics(self.limits[axis].max_rate_deg_s, self.limits[axis].max_accel_deg_s2,
                                             a.get("settle_s", 0.2), a.get("encoder_resolution_deg", 1e-5),
                                             a.get("position_deg", 0.0))
        self.tolerance_deg = settings.get("on_target_tolerance_deg", 1e-4)
        self.serial = settings.get("serial", "SIM-0001")

    def identify(self) -> Identity:
        return Identity("metrostand", "sim-turntable-3ax", self.serial, "sim")

    @property
    def kinematics(self) -> dict[str, AxisKinematics]:
        return self._kin

    def _until(self, t: float) -> Status:
        """A status that finishes at time ``t`` of the stand clock."""
        st = Status(waiter=lambda timeout: (wait_until(self.clock, t, timeout, self.name), st.set_finished()))
        return st

    def _axis(self, axis: str) -> AxisLimits:
        if axis not in self._kin:
            raise DeviceError(self.name, f"no axis {axis!r} (axes: {', '.join(AXES)})")
        return self.limits[axis]

    def move_to(self, targets: Mapping[str, float]) -> Status:
        for axis, t in targets.items():
            lim = self._axis(axis)
            if not lim.contains(t):
                raise DeviceError(self.name, f"{axis} target {t} deg outside [{lim.min_deg}, {lim.max_deg}]")
        now = self.clock.now()
        return self._until(max((self._kin[a].command(float(t), now) for a, t in targets.items()), default=now))

    def position(self) -> dict[str, float]:
        now = self.clock.now()
        return {a: k.reported_position(now) for a, k in self._kin.items()}

    def position_at(self, t_s: float) -> dict[str, float]:
        """Encoder readings (deg) at ``t_s`` (a :class:`~metrostand.devices.LatchingStage`): the kinematics' angles
        quantised as :meth:`position`'s, exact within the axes' present motion (a move or a rate segment)."""
        if t_s > self.clock.now():
            raise DeviceError(self.name, f"position_at({t_s}) asked for a moment after now ({self.clock.now()} s)")
        return {a: k.reported_position(t_s) for a, k in self._kin.items()}

    # -- RateStage -------------------------------------------------------------------------------
    rate_axes = AXES

    def start_rate(self, rates: Mapping[str, float]) -> Status:
        for axis, r in rates.items():
            if abs(r) > self._axis(axis).max_rate_deg_s:
                raise DeviceError(self.name, f"{axis} rate {r} deg/s above its limit of {self.limits[axis].max_rate_deg_s} deg/s")
        now = self.clock.now()
        return self._until(max((self._kin[a].command_rate(float(r), now) for a, r in rates.items()), default=now))

    def rate(self) -> dict[str, float]:
        now = self.clock.now()
        return {a: k.velocity(now) for a, k in self._kin.items()}

    def stop_rate(self, axes: Sequence[str]) -> Status:
        now = self.clock.now()
        for a in axes:
            self._axis(a)
            self._kin[a].command_rate(0.0, now)
        return self._until(max((self._kin[a].settled_at() for a in axes), default=now))

    def stop(self) -> None:
        now = self.clock.now()
        for k in self._kin.values():
            k.stop(now)

    def on_target(self) -> bool:
        now = self.clock.now()
        return all(k.on_target(now, self.tolerance_deg) for k in self._kin.values())

    def snapshot(self) -> dict[str, Any]:
        now = self.clock.now()
        return {a: k.true_position(now) for a, k in self._kin.items()}

    def restore(self, state: dict[str, Any]) -> None:
        for a, angle in state.items():
            k = self._kin[a]
            self._kin[a] = AxisKinematics(k.max_rate_deg_s, k.max_accel_deg_s2, k.settle_s, k.encoder_resolution_deg, angle)

    def close(self) -> None:
        self.stop()


def make_turntable(settings: dict[str, Any], ctx: DeviceContext) -> SimTurntable:
    return SimTurntable(ctx.name, ctx.clock, settings)
