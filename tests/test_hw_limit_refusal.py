"""A controller refusing a target beyond its own travel limit: the driver says that it is a limit.

Each emulated controller's outer axis travels only [-50, 50]° while the driver's (stand's) soft
limits allow [-90, 90]°, so the driver sends 75° and the controller refuses it with its protocol's
refusal (SCPI error -222, Modbus exception 3, SDO abort 0x06090030). SCPI and CANopen can be asked
for the limit (``:lim:pos?``, 0x607D) and the message names it; Modbus cannot, and says so. A
refusal that is not a limit (an open interlock on SCPI) keeps the controller's own words.
"""
import itertools

import pytest

from metrostand.conformance import recording_context
from metrostand.status import DeviceError

STAND_LIMITS = {a: {"min_deg": -90.0, "max_deg": 90.0} for a in ("outer", "middle", "inner")}
CONTROLLER_LIMITS = {**STAND_LIMITS, "outer": {"min_deg": -50.0, "max_deg": 50.0}}
_channels = itertools.count()


def _scpi():
    from metrostand.plugins.scpi_turntable.driver import ScpiTurntable
    from metrostand.plugins.scpi_turntable.emulator import ScpiTurntableEmulator

    emu = ScpiTurntableEmulator({"speed": 20.0, "settle_s": 0.0, "limits": CONTROLLER_LIMITS})
    url = emu.start()
    return emu, lambda ctx: ScpiTurntable({"url": url, "timeout_s": 0.5, "limits": STAND_LIMITS}, ctx)


def _modbus():
    from metrostand.plugins.modbus_turntable.driver import ModbusTurntable
    from metrostand.plugins.modbus_turntable.emulator import ModbusTurntableEmulator

    emu = ModbusTurntableEmulator({"speed": 20.0, "settle_s": 0.0, "limits": CONTROLLER_LIMITS})
    conn = emu.start("127.0.0.1:0")
    return emu, lambda ctx: ModbusTurntable({**conn, "timeout_s": 0.5, "limits": STAND_LIMITS}, ctx)


def _canopen():
    from metrostand.plugins.canopen_turntable.driver import CanopenTurntable
    from metrostand.plugins.canopen_turntable.emulator import CanopenTurntableEmulator

    emu = CanopenTurntableEmulator({"speed": 20.0, "settle_s": 0.0, "channel": f"limits-{next(_channels)}",
                                    "limits": CONTROLLER_LIMITS})
    conn = emu.start()
    return emu, lambda ctx: CanopenTurntable({**conn, "timeout_s": 0.3, "limits": STAND_LIMITS}, ctx)


CASES = {  # protocol: (rig, what the message says of the limit, the protocol's refusal in it)
    "scpi": (_scpi, "the controller's limit [-50, 50]", "instrument error -222"),
    "modbus": (_modbus, "the controller's own limit (it does not report it)", "Modbus exception 3 (illegal data value)"),
    "canopen": (_canopen, "the controller's limit [-50, 50]", "SDO abort 0x06090030"),
}


@pytest.mark.parametrize("protocol", list(CASES))
def test_target_beyond_the_controllers_limit_is_called_a_limit(protocol):
    rig, limit, refusal = CASES[protocol]
    emu, make = rig()
    ctx, _ = recording_context("table")
    stage = make(ctx)
    try:
        stage.move_to({"outer": 40.0}).wait(10)  # inside both: moves
        with pytest.raises(DeviceError) as err:
            stage.move_to({"outer": 75.0})
    finally:
        stage.close()
        emu.stop()
    text = str(err.value)
    assert text.startswith(f"table: target 75° on axis outer is beyond {limit}: the controller refused it ("), text
    assert refusal in text, text


def test_a_refusal_that_is_not_a_limit_keeps_the_controllers_words():
    emu, make = _scpi()
    ctx, _ = recording_context("table")
    stage = make(ctx)
    try:
        emu.table.faults.inject("interlock", None)
        with pytest.raises(DeviceError) as err:
            stage.move_to({"outer": 10.0})
    finally:
        stage.close()
        emu.stop()
    assert "interlock open" in str(err.value) and "limit" not in str(err.value), str(err.value)

