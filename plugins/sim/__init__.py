"""The ``sim`` plugin: a simulated three-axis turntable and a simulated single-star simulator.

Both run on the stand's clock (a shared :class:`metrostand.clock.SimClock` on an all-simulated stand).
The simulated star sensor lives in the multi-FOV plugin (``star_sensor/sim_multifov``).
"""
from __future__ import annotations

from metrostand.hooks import DeviceKind, hookimpl


@hookimpl
def metrostand_device_kinds() -> list[DeviceKind]:
    from . import light, turntable

    return [
        DeviceKind("turntable", "sim", turntable.make_turntable, turntable.SETTINGS_SCHEMA,
                   "simulated three-axis turntable (trapezoidal kinematics, settle, encoder quantisation)", simulated=True,
                   role="stage", limits=turntable.axis_limits),
        DeviceKind("light_source", "sim", light.make_light, light.SETTINGS_SCHEMA,
                   "simulated single-star simulator (on/off, level)", simulated=True, role="light"),
    ]
