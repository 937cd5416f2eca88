"""ACME turntables for metrostand: a vendor's plugin package, registered through the ``metrostand`` entry points.

It adds the device kind ``turntable/acme`` (a three-axis table simulated on the stand's clock with
its own fixed rate, 10 deg/s, and settle, 0.1 s) without touching metrostand itself.
"""
from __future__ import annotations

from typing import Any

from metrostand.devices import AxisLimits, Identity
from metrostand.hooks import DeviceContext, DeviceKind, hookimpl
from metrostand.kinematics import AxisKinematics
from metrostand.status import DeviceError, Status

SETTINGS_SCHEMA = {"type": "object", "additionalProperties": False,
                   "properties": {"model": {"enum": ["AT-300", "AT-500"]}, "range_deg": {"type": "number", "exclusiveMinimum": 0}}}


class AcmeTurntable:
    axes = ("outer", "middle", "inner")

    def __init__(self, name: str, ctx: DeviceContext, model: str, range_deg: float):
        self.name, self.clock, self.model = name, ctx.clock, model
        self.limits = {a: AxisLimits(-range_deg, range_deg, 10.0, 40.0) for a in self.axes}
        self._kin = {a: AxisKinematics(10.0, 40.0, 0.1, 1e-4) for a in self.axes}

    def identify(self) -> Identity:
        return Identity("ACME", self.model, "A-42", "2.7")

    def move_to(self, targets: dict[str, float]) -> Status:
        now = self.clock.now()
        for axis, t in targets.items():
            if axis not in self.limits:
                raise DeviceError(self.name, f"no axis {axis!r} (axes: {', '.join(self.axes)})")
            if not self.limits[axis].contains(t):
                raise DeviceError(self.name, f"{axis} {t} out of range")
        done = max(self._kin[a].command(t, now) for a, t in targets.items())
        st = Status(waiter=lambda timeout: (self.clock.sleep(done - self.clock.now()), st.set_finished()))
        return st

    def position(self) -> dict[str, float]:
        now = self.clock.now()
        return {a: k.reported_position(now) for a, k in self._kin.items()}

    def stop(self) -> None:
        for k in self._kin.values():
            k.stop(self.clock.now())

    def on_target(self) -> bool:
        return all(k.on_target(self.clock.now(), 1e-3) for k in self._kin.values())

    def close(self) -> None:
        self.stop()


def _make(settings: dict[str, Any], ctx: DeviceContext) -> AcmeTurntable:
    return AcmeTurntable(ctx.name, ctx, settings.get("model", "AT-300"), settings.get("range_deg", 170.0))


@hookimpl
def metrostand_device_kinds() -> list[DeviceKind]:
    return [DeviceKind("turntable", "acme", _make, SETTINGS_SCHEMA, "ACME AT-series three-axis turntable (simulated)", simulated=True,
                       role="stage")]
