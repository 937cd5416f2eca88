"""The stage logic every polled hardware turntable driver shares (SCPI, Modbus, CANopen).

A protocol driver implements three primitives per axis — start a move, read the axis, halt it — and
gets :class:`~metrostand.devices.RotaryStage`: soft-limit checks before anything is sent, a move
status that polls the axes until each reports its target within ``tolerance_deg`` and at rest, stuck
detection (an axis at rest off target for ``stall_s``), faults reported by the device raised as
:class:`DeviceError` naming device and axis. Angles in degrees, times in seconds of the device's clock
(the stand's: wall time on hardware; a replay runs the recorded bytes on a simulated clock, so that its
polling costs no wall time).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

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
        "timeout_s": {"type": "number", "exclusiveMinimum": 0, "description": "reply timeout of every read (s)"},
        "retries": {"type": "integer", "minimum": 0, "description": "retries of a transient fault"},
        "emulator": {"type": "object", "description": "start this device's emulator in-process (speed, faults, ...)"},
    }
    return {"type": "object", "additionalProperties": False, "properties": {**common, **properties}, "required": required}


class PolledStage:
    """Base of the hardware turntable drivers; subclasses implement ``_start``, ``_read``, ``_halt``, ``identify``."""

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
        start = self.clock.now()
        off_since: dict[str, float] = {}
        pending = dict(targets)
        try:
            while pending:
                now = self.clock.now()
                for axis in list(pending):
                    r = self._read(axis)
                    if r.fault:
                        raise DeviceError(self.name, f"axis {axis}: {r.fault} (at {r.position_deg:.6f} deg, target {pending[axis]} deg)")
                    off = abs(r.position_deg - pending[axis]) > self.tolerance_deg
                    if r.at_rest and not off:
                        del pending[axis]
                    elif not r.moving and off:
                        t0 = off_since.setdefault(axis, now)
                        if now - t0 > self.stall_s:
                            raise DeviceError(self.name, f"axis {axis} stuck at {r.position_deg:.6f} deg (target {pending[axis]} deg, at rest for {now - t0:.2f} s)")
                    else:
                        off_since.pop(axis, None)
                if not pending:
                    break
                if timeout is not None and now - start > timeout:
                    raise StatusTimeout(self.name, f"move of {', '.join(pending)} not on target within {timeout} s")
                self.clock.sleep(self.poll_s)
        except StatusTimeout:
            raise
        except DeviceError as exc:
            status.set_exception(exc)
            return
        status.set_finished()
