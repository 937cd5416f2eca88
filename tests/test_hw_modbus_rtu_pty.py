"""Modbus RTU on real serial ports: the emulator's pymodbus serial server opens one end of a pty pair, the
driver's pyserial client the other; the register map and limits of procedures/stands/emu_modbus.yaml."""
import struct
import threading
from pathlib import Path

import pytest
import yaml

from metrostand.conformance import Rig, TurntableConformance, recording_context
from metrostand.plugins.modbus_turntable.driver import ModbusTurntable
from metrostand.plugins.modbus_turntable.emulator import ModbusTurntableEmulator
from metrostand.transport.emulation import FAULT_KINDS
from pty_pair import PtyPair

STAND = Path(__file__).parents[1] / "procedures" / "stands" / "emu_modbus.yaml"
TABLE = yaml.safe_load(STAND.read_text())["devices"]["turntable"]["settings"]
MAP, LIMITS = TABLE["register_map"], TABLE["limits"]


@pytest.fixture
def rtu_rig():
    before = set(threading.enumerate())
    with PtyPair() as line:
        emu = ModbusTurntableEmulator({"speed": 20.0, "settle_s": 0.05, "framer": "rtu", "register_map": MAP, "limits": LIMITS})
        conn = emu.start(serial_port=line.a)
        ctx, events = recording_context("modbus_table")
        stage = ModbusTurntable({**conn, "serial_port": line.b, "register_map": MAP, "limits": LIMITS,
                                 "timeout_s": 0.15, "stall_s": 0.3, "poll_s": 0.002}, ctx)
        # a serial line has no connection to drop (test_drop_connection_loses_one_answer)
        supports = frozenset(FAULT_KINDS) - {"drop_connection"}
        yield Rig(stage, emu.table.faults, events, reply_timeout_s=0.15, supports=supports, extra={"ctx": ctx, "line": line})
        stage.close()
        emu.stop()
    assert set(threading.enumerate()) <= before, "threads left running"


class TestModbusRtuOnPtys(TurntableConformance):
    @pytest.fixture
    def rig(self, rtu_rig):
        return rtu_rig


def test_signed_32_bit_targets_cross_the_line(rtu_rig) -> None:
    """Targets beyond 16 bits and negative go out high word first and come back as written (1e-5 deg counts)."""
    targets = {"outer": -45.12345, "middle": 12.34567, "inner": -250.5}
    rtu_rig.stage.move_to(targets).wait(rtu_rig.move_timeout_s)
    assert rtu_rig.stage.position() == pytest.approx(targets, abs=1e-5)
    sent = b"".join(b for d, b in rtu_rig.extra["ctx"].raw if d == "tx")
    for axis, deg in targets.items():
        assert struct.pack(">i", round(deg * 100000)) in sent, axis
    assert rtu_rig.extra["line"].dropped == 0


def test_drop_connection_loses_one_answer(rtu_rig) -> None:
    """On a serial port a dropped connection is one lost answer; the emulated device keeps its port open."""
    rtu_rig.faults.inject("drop_connection", 1)
    assert rtu_rig.stage.position() == pytest.approx({"outer": 0.0, "middle": 0.0, "inner": 0.0})
    assert "retry" in [k for k, _ in rtu_rig.events]
    targets = {"outer": 1.0, "middle": -2.0, "inner": 3.0}
    rtu_rig.stage.move_to(targets).wait(rtu_rig.move_timeout_s)
    assert rtu_rig.stage.position() == pytest.approx(targets, abs=1e-5)


def test_late_reply_does_not_pass_for_the_next_axis(rtu_rig) -> None:
    """RTU replies carry no transaction id: the late answer to a timed-out read of one axis, arriving while
    the driver waits for the next axis' (slow but in time) answer, must not pass for that axis' reading."""
    stage, timeout = rtu_rig.stage, rtu_rig.reply_timeout_s
    targets = {"outer": 1.0, "middle": 2.0, "inner": 3.0}
    stage.move_to(targets).wait(rtu_rig.move_timeout_s)
    rtu_rig.faults.inject("delayed_reply", 1, delay_s=1.5 * timeout)  # read of outer: answered after its retry
    rtu_rig.faults.inject("delayed_reply", 1, after=2, delay_s=0.67 * timeout)  # read of middle, after the retry
    assert stage.position() == pytest.approx(targets, abs=1e-5)
    assert stage.position() == pytest.approx(targets, abs=1e-5)
    assert [f["command"] for k, f in rtu_rig.events if k == "retry"] == ["read outer"]
