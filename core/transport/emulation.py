"""Emulator-side pieces shared by every device emulator: a scaled wall clock, an emulated multi-axis
table built on :class:`~metrostand.kinematics.AxisKinematics`, and the fault plan.

Fault kinds (the same names in every emulator, the conformance kit and the stand files):

- ``no_reply``        the next request(s) get no answer
- ``delayed_reply``   the answer comes ``delay_s`` late
- ``corrupt``         the answer is garbled (bad CRC, garbled line, bad SDO frame)
- ``protocol_error``  the device refuses (SCPI error status, Modbus exception, SDO abort or EMCY)
- ``drop_connection`` the connection is closed (CANopen: the drive resets its communication)
- ``stuck_axis``      an axis holds its angle and ignores motion (``axis``: its name, default the first)
- ``interlock``       the safety interlock opens: every axis stops, moves are refused until cleared

A fault is armed ``on command`` (:meth:`FaultPlan.inject`), ``by schedule`` (``after`` requests,
from the emulator's settings) or, in a streaming emulator, ``on the next counter request``
(:meth:`FaultPlan.inject_on_request`); ``count`` is how many requests it hits (``None``: until cleared).
"""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Mapping

from .. import signals
from ..devices import AxisLimits
from ..errors import UserError
from ..kinematics import AxisKinematics
from ..validation import Issue, Marks, schema_issues

FAULT_KINDS = ("no_reply", "delayed_reply", "corrupt", "protocol_error", "drop_connection", "stuck_axis", "interlock")
REQUEST_FAULTS = frozenset(FAULT_KINDS[:5])  # act on one request's answer
STATE_FAULTS = frozenset(FAULT_KINDS[5:])  # change the emulated device's state
DEFAULT_DELAY_S = 0.5  # how late a ``delayed_reply`` answers without a ``delay_s`` (s)

FAULTS_SCHEMA: dict[str, Any] = {"type": "array", "items": {"type": "object", "required": ["kind"], "properties": {
    "kind": {"enum": list(FAULT_KINDS)}, "count": {"type": ["integer", "null"], "minimum": 1},
    "after": {"type": "integer", "minimum": 0}, "delay_s": {"type": "number", "minimum": 0}}}}
"""An emulator's ``faults`` schedule (its other fields: the fault's parameters, ``axis``); also checked in a stand
device's ``emulator:`` block whatever its plugin's schema says (:func:`fault_issues`)."""
TABLE_SETTINGS: dict[str, Any] = {
    "speed": {"type": "number", "exclusiveMinimum": 0, "description": "times faster than wall time"},
    "settle_s": {"type": "number", "minimum": 0},
    "rate_noise_deg_s": {"type": "number", "minimum": 0, "description": "measured rate noise, uniform within ± this (deg/s)"},
    "faults": FAULTS_SCHEMA}
"""The settings of an :class:`EmulatedTable` (JSON-schema properties) that every turntable emulator takes."""
ANGLES_SCHEMA: dict[str, Any] = {"type": "object", "additionalProperties": {"type": "number"}}
"""A streaming emulator's fixed table angles without a turntable (``angles_deg``: deg by axis name)."""


LISTEN_SCHEMA: dict[str, Any] = {"type": "string", "pattern": r"^(pty|([^:/\s]*:)?[0-9]{1,5})$",
                                 "description": "host:port (port 0: any free one), or pty"}
"""Where an in-process emulator serves (its ``listen`` setting in a stand device's ``emulator:`` block)."""


def emulator_settings_schema(properties: Mapping[str, Any], description: str | None = None) -> dict[str, Any]:
    """The JSON schema of an emulator's settings: of ``metrostand emulate NAME --settings FILE``
    (``Emulator.settings_schema``) and, with the in-process keys (``listen``, peer devices) among ``properties``, of a
    stand device's ``emulator:`` block. ``properties`` typed; any other setting is refused (a misspelt one is a
    located error, not a setting the emulator silently ignores)."""
    schema = {"type": "object", "additionalProperties": False, "properties": dict(properties)}
    return schema if description is None else {**schema, "description": description}


class ScaledClock:
    """Wall time run ``speed`` times faster (an emulated stand's hours pass in minutes)."""

    def __init__(self, speed: float = 1.0) -> None:
        self.speed = float(speed)
        self._t0 = time.monotonic()

    def now(self) -> float:
        return (time.monotonic() - self._t0) * self.speed

    def sleep(self, seconds: float) -> None:
        if seconds > 0:
            time.sleep(seconds / self.speed)


@dataclass
class Fault:
    kind: str
    count: int | None = 1
    after: int = 0
    params: dict[str, Any] = field(default_factory=dict)


class Hits(dict[str, Fault]):
    """The request faults that hit one request, by kind (:meth:`FaultPlan.take`)."""

    @property
    def delay_s(self) -> float | None:
        """How late the answer is due (s): the ``delayed_reply``'s ``delay_s``, ``None`` when none hit."""
        fault = self.get("delayed_reply")
        return None if fault is None else float(fault.params.get("delay_s", DEFAULT_DELAY_S))


def flip_byte(data: bytes, i: int, mask: int = 0x5A) -> bytes:
    """``data`` with byte ``i`` XOR ``mask``: a ``corrupt`` fault's frame, whose check sum no longer matches."""
    b = bytearray(data)
    b[i] ^= mask
    return bytes(b)


class FaultPlan:
    """Faults armed in an emulator; thread safe. ``on_state(fault, active)`` applies state faults."""

    def __init__(self, schedule: Iterable[Mapping[str, Any]] = (), on_state: Callable[[Fault, bool], None] | None = None):
        self._lock = threading.Lock()
        self._armed: list[Fault] = []
        self._on_request: list[Fault] = []
        self.on_state = on_state
        self.log: list[tuple[str, dict[str, Any]]] = []  # (kind, params) of every fault that fired
        for item in schedule:
            item = dict(item)
            self.inject(item.pop("kind"), item.pop("count", 1), item.pop("after", 0), **item)

    def inject(self, kind: str, count: int | None = 1, after: int = 0, **params: Any) -> None:
        """Arm a fault: it hits ``count`` requests (``None``: all until cleared) after ``after`` requests."""
        if kind not in FAULT_KINDS:
            raise ValueError(f"unknown fault kind {kind!r} (known: {', '.join(FAULT_KINDS)})")
        fault = Fault(kind, count, int(after), params)
        if kind in STATE_FAULTS and fault.after == 0:
            self._fire_state(fault)
            return
        with self._lock:
            self._armed.append(fault)

    def inject_on_request(self, kind: str, count: int | None = 1, after: int = 0, **params: Any) -> None:
        """Arm a fault (:meth:`inject`) when a client next asks the streaming emulator to number its frames
        (:meth:`counter_requested`): it hits the ``after``-th frame of the numbered burst on (a capture's frames,
        whatever the timing)."""
        if kind not in REQUEST_FAULTS:
            raise ValueError(f"{kind!r} is no fault of a frame (known: {', '.join(sorted(REQUEST_FAULTS))})")
        with self._lock:
            self._on_request.append(Fault(kind, count, int(after), params))

    def counter_requested(self) -> None:
        """Called by a streaming emulator when a counter request arrives: arms what :meth:`inject_on_request` holds."""
        with self._lock:  # frame faults only (checked on holding): armed as they are, no state fault to fire
            self._armed += self._on_request
            self._on_request = []

    def clear(self, kind: str | None = None) -> None:
        """Disarm faults (all, or of one kind; those held for the next counter request too) and undo state faults."""
        with self._lock:
            self._armed = [f for f in self._armed if kind is not None and f.kind != kind]
            self._on_request = [f for f in self._on_request if kind is not None and f.kind != kind]
        if self.on_state is not None:
            for k in STATE_FAULTS if kind is None else {kind} & STATE_FAULTS:
                self.on_state(Fault(k), False)

    def take(self) -> Hits:
        """Called once per request: the request faults that hit it (state faults due now are applied)."""
        hits = Hits()
        due_state: list[Fault] = []
        with self._lock:
            keep: list[Fault] = []
            for f in self._armed:
                if f.after > 0:
                    f.after -= 1
                    keep.append(f)
                    continue
                if f.kind in STATE_FAULTS:
                    due_state.append(f)
                    continue
                if f.kind not in hits:
                    hits[f.kind] = f
                    if f.count is not None:
                        f.count -= 1
                if f.count is None or f.count > 0:
                    keep.append(f)
            self._armed = keep
            self.log.extend((f.kind, dict(f.params)) for f in hits.values())
        for f in due_state:
            self._fire_state(f)
        return hits

    def _fire_state(self, fault: Fault) -> None:
        with self._lock:
            self.log.append((fault.kind, dict(fault.params)))
        if self.on_state is None:
            raise ValueError(f"this emulator cannot apply {fault.kind!r}")
        self.on_state(fault, True)


class EmulatedTable:
    """The mechanics behind an emulated turntable: named axes on AxisKinematics, limits, interlock.

    Angles in degrees, times in seconds of ``clock`` (a :class:`ScaledClock` by default). Thread safe.
    Rate mode: an axis ramps at its ``max_accel_deg_s2`` to the commanded rate and holds it exactly; the
    rate it reports is that true rate plus uniform noise within ±``rate_noise_deg_s`` (seeded by
    ``rate_noise_seed``), so its stated accuracy is :attr:`rate_accuracy_deg_s` (each emulator adds the
    resolution of its own rate encoding). A commanded stop ramps a spinning axis down to rest; an
    interlock trip stops it at once.
    """

    def __init__(self, axes: Iterable[str] = ("outer", "middle", "inner"), *, speed: float = 1.0,
                 limits: Mapping[str, AxisLimits] | None = None, settle_s: float = 0.2,
                 encoder_resolution_deg: float = 1e-5, schedule: Iterable[Mapping[str, Any]] = (),
                 rate_noise_deg_s: float = 0.0, rate_noise_seed: int = 0):
        import random

        self.rate_accuracy_deg_s = self.rate_noise_deg_s = float(rate_noise_deg_s)
        self._rng = random.Random(rate_noise_seed)
        self.clock = ScaledClock(speed)
        self.names = tuple(axes)
        self.limits = {a: (limits or {}).get(a, AxisLimits()) for a in self.names}
        self.axes = {a: AxisKinematics(self.limits[a].max_rate_deg_s, self.limits[a].max_accel_deg_s2, settle_s,
                                       encoder_resolution_deg) for a in self.names}
        self.interlock_closed = True
        self.stuck: set[str] = set()
        self.stop_requests: list[str] = []  # axes, in the order the driver asked to stop them
        self.motion_requests: list[tuple[str, str, float]] = []  # ("move", axis, deg) / ("rate", axis, deg/s), as asked
        self.lock = threading.RLock()
        self.faults = FaultPlan(schedule, on_state=self._on_state)

    def now(self) -> float:
        return self.clock.now()

    def _on_state(self, fault: Fault, active: bool) -> None:
        with self.lock:
            now = self.now()
            if fault.kind == "interlock":
                self.interlock_closed = not active
                if active:
                    for ax in self.axes.values():
                        ax.stop(now)
            elif fault.kind == "stuck_axis":
                names = [fault.params.get("axis", self.names[0])] if active else list(self.stuck)
                for name in names:
                    self.axes[name].set_stuck(active, now)
                    (self.stuck.add if active else self.stuck.discard)(name)

    def move(self, axis: str, target_deg: float) -> str | None:
        """Start a move; returns why it is refused (interlock open, outside limits) or ``None``."""
        with self.lock:
            self.motion_requests.append(("move", axis, target_deg))
            if not self.interlock_closed:
                return "interlock open"
            if not self.limits[axis].contains(target_deg):
                return f"target {target_deg} outside [{self.limits[axis].min_deg}, {self.limits[axis].max_deg}]"
            self.axes[axis].command(target_deg, self.now())
            return None

    def stop(self, axis: str, commanded: bool = True) -> None:
        """Stop an axis where it is (a spinning one on its ramp); ``commanded`` stops (the driver asked) are kept
        in ``stop_requests``."""
        with self.lock:
            if commanded:
                self.stop_requests.append(axis)
            k = self.axes[axis]
            if k.commanded_rate_deg_s is not None and k.moving(self.now()):
                k.command_rate(0.0, self.now())
            else:
                k.stop(self.now())

    def spin(self, axis: str, rate_deg_s: float) -> str | None:
        """Rate mode: ramp to ``rate_deg_s`` (deg/s); returns why it is refused (interlock open, above the limit) or ``None``."""
        with self.lock:
            self.motion_requests.append(("rate", axis, rate_deg_s))
            if not self.interlock_closed:
                return "interlock open"
            if abs(rate_deg_s) > self.limits[axis].max_rate_deg_s:
                return f"rate {rate_deg_s} above {self.limits[axis].max_rate_deg_s} deg/s"
            self.axes[axis].command_rate(rate_deg_s, self.now())
            return None

    def rate(self, axis: str) -> float:
        """Measured rate (deg/s): the true rate plus the rate noise (none at rest)."""
        with self.lock:
            k = self.axes[axis]
            v = k.velocity(self.now())
            return v + self._rng.uniform(-self.rate_noise_deg_s, self.rate_noise_deg_s) if v != 0.0 else 0.0

    def commanded_rates(self) -> dict[str, float | None]:
        """Per axis the rate commanded in rate mode (deg/s), ``None`` in position mode: what tests read."""
        with self.lock:
            return {a: k.commanded_rate_deg_s for a, k in self.axes.items()}

    def still(self) -> bool:
        """No axis is moving."""
        with self.lock:
            now = self.now()
            return not any(k.moving(now) for k in self.axes.values())

    def position(self, axis: str) -> float:
        with self.lock:
            return self.axes[axis].reported_position(self.now())

    def true_angles(self) -> dict[str, float]:
        """True angle of every axis now (deg): what an emulated sensor on the table sees."""
        with self.lock:
            now = self.now()
            return {a: k.true_position(now) for a, k in self.axes.items()}

    def status(self, axis: str) -> tuple[bool, bool]:
        """(moving, at rest) of one axis."""
        with self.lock:
            now = self.now()
            k = self.axes[axis]
            return k.moving(now), k.at_rest(now)

    def in_position(self, axis: str, tolerance_deg: float) -> bool:
        with self.lock:
            return self.axes[axis].on_target(self.now(), tolerance_deg)


def fault_issues(settings: Any, marks: Marks, base: tuple = ()) -> list[Issue]:
    """The problems of the ``faults`` schedule of emulator ``settings`` found at ``base`` in a file (``marks``):
    checked where a stand (a device's ``emulator:`` block, whatever its plugin's schema says) or an ``emulate
    --settings`` file is read, so that a misspelt kind is a located error before any emulator starts."""
    if not isinstance(settings, dict) or "faults" not in settings:
        return []
    return schema_issues(settings["faults"], FAULTS_SCHEMA, marks, (*base, "faults"))


def stand_serial(settings: Mapping[str, Any], emu: dict[str, Any], device: str) -> None:
    """Give a sensor's in-process emulator (its ``emulator:`` block ``emu``) the device's ``serial`` setting as the
    serial it reports, as a simulated sensor reports its ``serial``: the stand names its unit once, where a real
    stream's driver takes it. An ``emulator: {serial: ...}`` naming another unit is refused."""
    given = settings.get("serial")
    if not given:
        return
    own = emu.setdefault("serial", given)
    if own != given:
        raise UserError(f"device {device!r}: settings serial {given!r} and emulator.serial {own!r} name two units",
                        hint="give the unit's serial once, as the device's serial setting")


def with_requested_emulator(settings: Mapping[str, Any], ctx: Any, start: Callable[[dict[str, Any]], tuple[Any, dict[str, Any]]],
                            make: Callable[[dict[str, Any], Any], Any]) -> Any:
    """Honour a device's ``emulator:`` setting: start the emulator in-process, stop it with the device.

    ``start(emulator_settings)`` returns (emulator, connection settings to use); ``make(settings, emulator)``
    builds the driver on the device's settings with those merged in (and ``emulator`` removed), ``emulator``
    ``None`` without one. The driver is returned with the emulator as its ``emulator``.
    """
    settings = dict(settings)
    emu_settings = settings.pop("emulator", None)
    emulator = None
    if emu_settings is not None:
        emulator, connection = start(dict(emu_settings))
        ctx.on_close.append(emulator.stop)
        ctx.record_event("emulator", {"device": ctx.name, **{k: str(v) for k, v in connection.items()}})
        settings.update(connection)
    device = make(settings, emulator)
    device.emulator = emulator
    return device


def serve_until_interrupted(stop: Callable[[], None], banner: str) -> None:
    """Foreground part of ``metrostand emulate`` and ``archive serve``: print ``banner``, wait for Ctrl-C (or SIGTERM,
    SIGHUP: :mod:`metrostand.signals`), then ``stop()``."""
    stopped = threading.Event()
    restore = signals.install(lambda signum, frame: stopped.set())
    try:  # the banner inside: a signal right after it is written (a script that waits for it) is caught too
        print(f"{banner} (Ctrl-C to stop)", flush=True)
        stopped.wait()
    finally:
        restore()
        stop()
