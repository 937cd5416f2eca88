"""The stage logic every polled hardware turntable driver shares (SCPI, Modbus, CANopen, third parties').

A protocol driver implements three operations per axis — start a move (``_start``), read the axis
(``_read``), halt it (``_halt``) — and ``identify``, and gets :class:`~metrostand.devices.RotaryStage`: soft-limit checks before anything is sent, a move
status that polls the axes until each reports its target within ``tolerance_deg`` and at rest, stuck
detection (an axis at rest off target for ``stall_s``), faults reported by the device raised as
:class:`DeviceError` naming device and axis. Angles in degrees, times in seconds of the device's clock
(the stand's: wall time on hardware; a replay runs the recorded bytes on a simulated clock, so that its
polling costs no wall time).

A driver whose device has a rate mode derives from :class:`PolledRateStage` and implements two more
operations — command a rate (``_start_rate``), read the actual rate (``_read_rate``) — to get :class:`~metrostand.devices.RateStage`:
rates above the axis' ``max_rate_deg_s`` refused before anything is sent, a status that polls until
each axis runs within ``rate_tolerance_deg_s`` of its rate, and a rate stop (the ``_halt`` primitive,
which stops an axis in either mode) that polls until the axes are at rest. An axis that has not reached
its rate (or rest) ``stall_s`` after its ramp should have ended (``|Δrate| / max_accel_deg_s2``) is a
:class:`DeviceError` naming it.

These underscore-named per-axis operations are the public extension API of :class:`PolledStage` and
:class:`PolledRateStage`: a driver overrides them, only the base class calls them (docs/writing-a-driver.md).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Sequence

from ..clock import Clock, WallClock
from ..devices import AxisLimits, Identity
from ..status import DeviceError, Status, StatusTimeout

AXES = ("outer", "middle", "inner")


@dataclass(frozen=True)
class AxisReading:
    position_deg: float
    moving: bool
    at_rest: bool
    fault: str | None = None  # what the device reports as wrong (interlock open, drive fault ...)


class Refused(DeviceError):
    """The controller refused a request (a Modbus exception response, an SDO abort); ``code`` is its own code."""

    def __init__(self, device: str, message: str, code: int):
        super().__init__(device, message)
        self.code = code


def beyond_limit(name: str, axis: str, target_deg: float, limit: tuple[float, float] | None, refusal: str) -> DeviceError:
    """The controller refused ``target_deg`` as out of its range: say so, with its limit (deg) where it reports one."""
    where = f"the controller's limit [{limit[0]:g}, {limit[1]:g}]" if limit else "the controller's own limit (it does not report it)"
    return DeviceError(name, f"target {target_deg:g}° on axis {axis} is beyond {where}: the controller refused it ({refusal}); "
                             f"narrow this stand's limits of {axis} to the controller's")


def limits_from_settings(settings: Mapping[str, Any], axes: tuple[str, ...]) -> dict[str, AxisLimits]:
    given = settings.get("limits", {})
    return {a: AxisLimits(**given.get(a, {})) for a in axes}


def stage_settings_schema(properties: dict[str, Any], required: list[str]) -> dict[str, Any]:
    """JSON schema of a turntable's settings: the protocol's own ``properties`` plus the common ones."""
    limit = {"type": "object", "additionalProperties": False, "properties": {
        "min_deg": {"type": "number"}, "max_deg": {"type": "number"},
        "max_rate_deg_s": {"type": "number", "exclusiveMinimum": 0},
        "max_accel_deg_s2": {"type": "number", "exclusiveMinimum": 0}}}
    common = {
        "kind": {"type": "string"}, "plugin": {"type": "string"},
        "limits": {"type": "object", "additionalProperties": False, "properties": {a: limit for a in AXES}},
        "tolerance_deg": {"type": "number", "exclusiveMinimum": 0, "description": "on-target tolerance (deg)"},
        "poll_s": {"type": "number", "exclusiveMinimum": 0, "description": "status poll period during a move (s)"},
        "stall_s": {"type": "number", "exclusiveMinimum": 0, "description": "at rest off target this long = stuck (s)"},
        "rate_tolerance_deg_s": {"type": "number", "exclusiveMinimum": 0,
                                 "description": "an axis runs at its commanded rate within this (deg/s)"},
        "timeout_s": {"type": "number", "exclusiveMinimum": 0, "description": "reply timeout of every read (s)"},
        "retries": {"type": "integer", "minimum": 0, "description": "retries of a transient fault"},
        "emulator": {"type": "object", "description": "start this device's emulator in-process (speed, faults, ...)"},
    }
    return {"type": "object", "additionalProperties": False, "properties": {**common, **properties}, "required": required}


class PolledStage:
    """Base of the hardware turntable drivers. Subclasses implement the per-axis operations ``_start(axis,
    target_deg)``, ``_read(axis) -> AxisReading``, ``_halt(axis)`` and ``identify()`` (the extension API: overridden
    by a driver, called only by this class; docs/writing-a-driver.md), and ``close()`` if they hold a transport."""

    def __init__(self, name: str, axes: tuple[str, ...], limits: Mapping[str, AxisLimits], *,
                 tolerance_deg: float = 1e-3, poll_s: float = 0.01, stall_s: float = 1.0, clock: Clock | None = None):
        self.name = name
        self.clock = clock or WallClock()
        self.axes = tuple(axes)
        self.limits = dict(limits)
        self.tolerance_deg = float(tolerance_deg)
        self.poll_s = float(poll_s)
        self.stall_s = float(stall_s)
        self._targets: dict[str, float] = {}

    # -- protocol primitives (per axis) ----------------------------------------------------------
    def _start(self, axis: str, target_deg: float) -> None:
        raise NotImplementedError

    def _read(self, axis: str) -> AxisReading:
        raise NotImplementedError

    def _halt(self, axis: str) -> None:
        raise NotImplementedError

    def identify(self) -> Identity:
        raise NotImplementedError

    def close(self) -> None:
        pass

    # -- RotaryStage -----------------------------------------------------------------------------
    def move_to(self, targets: Mapping[str, float]) -> Status:
        for axis, target in targets.items():
            if axis not in self.limits:
                raise DeviceError(self.name, f"unknown axis {axis!r} (axes: {', '.join(self.axes)})")
            lim = self.limits[axis]
            if not lim.contains(float(target)):
                raise DeviceError(self.name, f"axis {axis}: target {target} deg outside soft limits [{lim.min_deg}, {lim.max_deg}]")
        for axis, target in targets.items():
            self._targets[axis] = float(target)
            self._start(axis, float(target))
        moving = {a: float(t) for a, t in targets.items()}
        status = Status(waiter=lambda timeout: self._await(status, moving, timeout))
        return status

    def position(self) -> dict[str, float]:
        return {a: self._read(a).position_deg for a in self.axes}

    def stop(self) -> None:
        """Halt every axis, even when halting one of them fails; then raise naming the axes not halted and the
        first error."""
        failed: dict[str, DeviceError] = {}
        for a in self.axes:
            try:
                self._halt(a)
            except DeviceError as exc:
                failed[a] = exc
        self._targets.clear()
        if failed:
            halted = [a for a in self.axes if a not in failed]
            first = str(next(iter(failed.values()))).removeprefix(f"{self.name}: ")
            raise DeviceError(self.name, f"axes not halted: {', '.join(failed)}"
                              f"{' (halted: ' + ', '.join(halted) + ')' if halted else ''}; {first}")

    def on_target(self) -> bool:
        for a in self.axes:
            r = self._read(a)
            target = self._targets.get(a, r.position_deg)
            if r.fault or not r.at_rest or abs(r.position_deg - target) > self.tolerance_deg:
                return False
        return True

    def _await(self, status: Status, targets: dict[str, float], timeout: float | None) -> None:
        off_since: dict[str, float] = {}

        def arrived(axis: str, target: float, now: float, elapsed: float) -> bool:
            r = self._read(axis)
            if r.fault:
                raise DeviceError(self.name, f"axis {axis}: {r.fault} (at {r.position_deg:.6f} deg, target {target} deg)")
            off = abs(r.position_deg - target) > self.tolerance_deg
            if r.at_rest and not off:
                return True
            if not r.moving and off:
                t0 = off_since.setdefault(axis, now)
                if now - t0 > self.stall_s:
                    raise DeviceError(self.name, f"axis {axis} stuck at {r.position_deg:.6f} deg (target {target} deg, at rest for {now - t0:.2f} s)")
            else:
                off_since.pop(axis, None)
            return False

        self._poll(status, dict(targets), arrived, "move of {} not on target", timeout)

    def _poll(self, status: Status, pending: dict[str, float], done: Any, what: str, timeout: float | None) -> None:
        """Poll ``done(axis, goal, now, elapsed)`` for each pending axis every ``poll_s`` until all are done; a
        DeviceError it raises fails ``status``; past ``timeout`` raise StatusTimeout (``what`` names the axes)."""
        start = self.clock.now()
        try:
            while pending:
                now = self.clock.now()
                for axis in list(pending):
                    if done(axis, pending[axis], now, now - start):
                        del pending[axis]
                if not pending:
                    break
                if timeout is not None and now - start > timeout:
                    raise StatusTimeout(self.name, f"{what.format(', '.join(pending))} within {timeout} s")
                self.clock.sleep(self.poll_s)
        except StatusTimeout:
            raise
        except DeviceError as exc:
            status.set_exception(exc)
            return
        status.set_finished()


class PolledRateStage(PolledStage):
    """A :class:`PolledStage` with a rate mode; subclasses also implement ``_start_rate(axis, rate_deg_s)`` and
    ``_read_rate(axis) -> deg/s`` (extension API, as :class:`PolledStage`'s).

    ``rate_axes``: the axes with a rate mode (default all). ``_halt`` must stop an axis in rate mode too
    (the teardown's ``stop()`` relies on it).
    """

    def __init__(self, *args: Any, rate_tolerance_deg_s: float = 0.01, rate_axes: Sequence[str] | None = None, **kw: Any):
        super().__init__(*args, **kw)
        self.rate_tolerance_deg_s = float(rate_tolerance_deg_s)
        self.rate_axes = tuple(self.axes if rate_axes is None else rate_axes)

    # -- protocol primitives (per axis) ----------------------------------------------------------
    def _start_rate(self, axis: str, rate_deg_s: float) -> None:
        raise NotImplementedError

    def _read_rate(self, axis: str) -> float:
        raise NotImplementedError

    # -- RateStage -------------------------------------------------------------------------------
    def start_rate(self, rates: Mapping[str, float]) -> Status:
        for axis, rate in rates.items():
            if axis not in self.rate_axes:
                raise DeviceError(self.name, f"axis {axis!r} has no rate mode (rate axes: {', '.join(self.rate_axes) or 'none'})")
            lim = self.limits[axis]
            if abs(float(rate)) > lim.max_rate_deg_s:
                raise DeviceError(self.name, f"axis {axis}: rate {rate} deg/s above its limit of {lim.max_rate_deg_s} deg/s")
        before = {a: self._read_rate(a) for a in rates}
        for axis, rate in rates.items():
            self._targets.pop(axis, None)
            self._start_rate(axis, float(rate))
        goal = {a: float(r) for a, r in rates.items()}
        status = Status(waiter=lambda timeout: self._await_rate(status, goal, before, timeout))
        return status

    def rate(self) -> dict[str, float]:
        return {a: self._read_rate(a) for a in self.axes}

    def stop_rate(self, axes: Sequence[str]) -> Status:
        before = {a: self._read_rate(a) for a in axes}
        for axis in axes:
            self._halt(axis)
        status = Status(waiter=lambda timeout: self._await_rate(status, {a: 0.0 for a in axes}, before, timeout))
        return status

    def _await_rate(self, status: Status, goal: dict[str, float], before: dict[str, float], timeout: float | None) -> None:
        """Poll until each axis of ``goal`` runs at its rate (at rest for rate 0), within its ramp time plus ``stall_s``."""
        def at_rate(axis: str, rate: float, now: float, elapsed: float) -> bool:
            r = self._read(axis)
            if r.fault:
                raise DeviceError(self.name, f"axis {axis}: {r.fault} (at {r.position_deg:.6f} deg, rate {rate} deg/s commanded)")
            v = self._read_rate(axis)
            if abs(v - rate) <= self.rate_tolerance_deg_s and (rate != 0.0 or not r.moving):
                return True
            late = elapsed - abs(rate - before[axis]) / self.limits[axis].max_accel_deg_s2
            if late > self.stall_s:
                raise DeviceError(self.name, f"axis {axis} at {v:.6f} deg/s, commanded {rate} deg/s, {late:.2f} s after its ramp should have ended")
            return False

        self._poll(status, dict(goal), at_rate, "{} not at the commanded rate", timeout)
