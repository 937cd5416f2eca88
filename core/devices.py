"""Device interfaces of a test stand, as small ``typing.Protocol``s.

Every implementation (simulated, emulated, real hardware, replay) satisfies one of these; the engine
knows nothing else about a device. Units: stage angles in degrees (the stand and procedure files use
degrees), rates in deg/s, times in seconds of the device's clock; a sensor's units are in its ``describe()``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping, Protocol, Sequence, runtime_checkable

from .readings import Channel, Reading
from .status import Status


@dataclass(frozen=True)
class Identity:
    """What a device says about itself (``*IDN?`` and its kin)."""

    vendor: str
    model: str
    serial: str = ""
    firmware: str = ""

    def as_dict(self) -> dict[str, str]:
        return {"vendor": self.vendor, "model": self.model, "serial": self.serial, "firmware": self.firmware}


@dataclass(frozen=True)
class AxisLimits:
    """Soft limits of one stage axis: position range (deg), rate and acceleration limits.

    ``continuous``: the axis may turn without end during a rate segment (slip rings); only the stand's
    ``safety`` block can say so. Moves are checked against the position range whatever it says.
    """

    min_deg: float = -360.0
    max_deg: float = 360.0
    max_rate_deg_s: float = 20.0
    max_accel_deg_s2: float = 50.0
    continuous: bool = False

    def contains(self, angle_deg: float) -> bool:
        """Whether ``angle_deg`` lies in [min_deg, max_deg]; never for a non-finite angle or position limit (a NaN
        or infinite limit is a broken limit, never "no limit")."""
        return self.finite() and math.isfinite(angle_deg) and self.min_deg <= angle_deg <= self.max_deg

    def finite(self) -> bool:
        """Whether both position limits are finite numbers."""
        return math.isfinite(self.min_deg) and math.isfinite(self.max_deg)


@runtime_checkable
class Device(Protocol):
    name: str

    def identify(self) -> Identity: ...

    def close(self) -> None: ...


@runtime_checkable
class RotaryStage(Device, Protocol):
    """A stage with named rotary axes (``outer``, ``middle``, ``inner`` for a three-axis table)."""

    axes: tuple[str, ...]
    limits: Mapping[str, AxisLimits]

    def move_to(self, targets: Mapping[str, float]) -> Status:
        """Start moving the named axes to ``targets`` (deg); the status finishes once on target."""

    def position(self) -> dict[str, float]:
        """Reported angle of every axis (deg)."""

    def stop(self) -> None:
        """Stop all axes now (also used by the teardown: must not raise for a stage already at rest)."""

    def on_target(self) -> bool:
        """True when every axis is at its last commanded target and at rest."""


@runtime_checkable
class RateStage(RotaryStage, Protocol):
    """Optional capability of a stage: spin axes at a constant commanded rate (a rate table).

    Rates in deg/s, signed (positive: increasing angle). :meth:`RotaryStage.stop` also stops spinning
    axes (the teardown relies on it). Limits are checked by the engine's plan before anything moves;
    the stage refuses a rate above its own ``max_rate_deg_s`` before sending anything.
    """

    rate_axes: tuple[str, ...]  # the axes that can run at a commanded rate

    def start_rate(self, rates: Mapping[str, float]) -> Status:
        """Ramp the named axes to ``rates`` (deg/s); the status finishes once each axis runs at its rate."""

    def rate(self) -> dict[str, float]:
        """Actual rate of every axis (deg/s), as the device measures it."""

    def stop_rate(self, axes: Sequence[str]) -> Status:
        """Ramp the named axes down to rest; the status finishes once they are at rest."""


@runtime_checkable
class LatchingStage(RotaryStage, Protocol):
    """Optional capability of a stage: its axes' angles at a past instant of the stand clock.

    What a real stand provides for it: an encoder latch triggered by the sensor's exposure strobe (or a
    trigger line the engine drives), or the controller's timestamped position record on the clock the
    sensor's timestamps use. Used where angles change during a sensor's exposure (a sweep's frames).
    """

    def position_at(self, t_s: float) -> dict[str, float]:
        """Reported angle of every axis (deg) at stand-clock time ``t_s`` (s, not after now)."""


@dataclass(frozen=True)
class LightState:
    on: bool
    level: float  # 0..1


@runtime_checkable
class LightSource(Device, Protocol):
    """A light source (a target simulator, a lamp): on/off and a relative level."""

    def set_on(self, on: bool) -> None: ...

    def set_level(self, level: float) -> None:
        """Relative output 0..1."""

    def state(self) -> LightState: ...


@runtime_checkable
class Sensor(Device, Protocol):
    """Any sensor: ``describe()`` says what its readings hold, ``capture(n)`` takes ``n`` samples."""

    def describe(self) -> list[Channel]:
        """Its channels (name, unit, shape, dtype), the same for every capture."""

    def capture(self, n_frames: int) -> list[Reading]:
        """Take ``n_frames`` consecutive samples (frames) and return them as timestamped blocks."""


@runtime_checkable
class Checkpointable(Protocol):
    """Optional for any device: its state at a point boundary, so a resumed run continues bit-identically.

    ``snapshot()`` returns JSON-serialisable state (a simulated sensor's frame counter, a simulated
    stage's axis angles); ``restore(state)`` puts the device back into it. The runner stores the
    snapshots with every completed point and restores them on ``--resume``.
    """

    def snapshot(self) -> dict[str, Any]: ...

    def restore(self, state: dict[str, Any]) -> None: ...
