"""Modbus RTU on real serial ports: the emulator's pymodbus serial server opens one end of a pty pair, the
driver's pyserial client the other; the register map and limits of procedures/stands/emu_modbus.yaml.
A stand file starts the emulator on a serial line itself: on its own pty pair (``listen: pty``,
procedures/stands/emu_modbus_rtu.yaml) or on a given port (``serial_port``, the driver on the line's other end)."""
import struct
import threading
from pathlib import Path

import pytest
import yaml

from metrostand.conformance import Rig, TurntableConformance, recording_context
from metrostand.conformance.runs import run_emulated
from metrostand.plugins.modbus_turntable.driver import ModbusTurntable
from metrostand.plugins.modbus_turntable.emulator import ModbusTurntableEmulator
from metrostand.plugins.modbus_turntable.pty_pair import PtyPair
from metrostand.registry import default_registry
from metrostand.replay import replay
from metrostand.runlog import RunLogReader
from metrostand.stand import load_stand
from metrostand.transport.emulation import FAULT_KINDS
from metrostand.validation import ValidationFailed

STANDS = Path(__file__).parents[1] / "procedures" / "stands"
STAND = STANDS / "emu_modbus.yaml"
RTU_STAND = STANDS / "emu_modbus_rtu.yaml"
TABLE = yaml.safe_load(STAND.read_text())["devices"]["turntable"]["settings"]
MAP, LIMITS = TABLE["register_map"], TABLE["limits"]
# The driver's reply timeout T. A late reply is injected 1.5 T after its request: past the first wait, within
# the out-wait that follows it, 0.5 T either side. Measured at load average 14 on this project's 2-core host, a
# position query over RTU on a pty pair (three exchanges through pyserial, the pty and pymodbus' server thread)
# took 32 ms median, 92 ms at the 99th percentile and 199 ms at most (SCPI on a pty: 21 ms at most): more than
# the 75 ms margins of the 0.15 s used before. 0.5 s gives 0.25 s; persistent faults cost 6 T per test.
REPLY_TIMEOUT_S = 0.5
GRID = """name: rtu_grid
parameters: {}
steps:
  - light: {on: true, level: 1.0}
  - select_fov: {fov: 1}
  - grid: {half_width_deg: 0.5, step_deg: 0.5, frames: 3, settle_s: 0.0, test_every: 0}
  - light: {on: false}
"""


@pytest.fixture
def no_threads_left():
    before = set(threading.enumerate())
    yield
    assert set(threading.enumerate()) <= before, "threads left running"


@pytest.fixture
def rtu_rig(no_threads_left):
    with PtyPair() as line:
        emu = ModbusTurntableEmulator({"speed": 20.0, "settle_s": 0.05, "framer": "rtu", "register_map": MAP, "limits": LIMITS})
        conn = emu.start(serial_port=line.a)
        ctx, events = recording_context("modbus_table")
        stage = ModbusTurntable({**conn, "serial_port": line.b, "register_map": MAP, "limits": LIMITS,
                                 "timeout_s": REPLY_TIMEOUT_S, "stall_s": 0.3, "poll_s": 0.002}, ctx)
        # a serial line has no connection to drop (test_drop_connection_loses_one_answer)
        supports = frozenset(FAULT_KINDS) - {"drop_connection"}
        yield Rig(stage, emu.table.faults, events, reply_timeout_s=REPLY_TIMEOUT_S, supports=supports, extra={"ctx": ctx, "line": line},
                  rate_accuracy_deg_s=emu.rate_accuracy_deg_s)
        stage.close()
        emu.stop()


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
    # the read of outer times out at T and is out-waited until 2 T, its answer comes at 1.5 T; the read of middle
    # (after the retry) is answered at 0.5 T: slow, but in time. Each of the three margins is 0.5 T.
    rtu_rig.faults.inject("delayed_reply", 1, delay_s=1.5 * timeout)  # read of outer: answered after its retry
    rtu_rig.faults.inject("delayed_reply", 1, after=2, delay_s=0.5 * timeout)  # read of middle, after the retry
    assert stage.position() == pytest.approx(targets, abs=1e-5)
    assert stage.position() == pytest.approx(targets, abs=1e-5)
    assert [f["command"] for k, f in rtu_rig.events if k == "retry"] == ["read outer"]


def _grid_run(tmp_path, stand):
    """The 9-point grid on ``stand``: complete, the turntable's RTU frames in the run log, and replayable."""
    procedure = tmp_path / "grid.yaml"
    procedure.write_text(GRID)
    run = run_emulated(procedure, stand, tmp_path / "run.mcap")
    assert run.error is None, run.error
    assert [p.seq for p in RunLogReader(run.path).points()] == list(range(9))
    assert any(True for _ in RunLogReader(run.path).iter_topic("/transport/turntable/bytes")), "no turntable bytes logged"
    rep = replay(run.path)
    assert rep.divergence is None and rep.points == 9, rep
    return run


def test_stand_emulates_rtu_on_its_own_pty_pair(tmp_path, no_threads_left) -> None:
    """``emulator: {listen: pty}``: the emulator serves RTU on one end of its pty pair, the driver gets the other."""
    run = _grid_run(tmp_path, RTU_STAND)
    emu, stage = run.emulator("turntable"), run.devices["turntable"]
    assert emu.framer == "rtu" and emu.serial_port.startswith("/dev/")
    assert stage.rtu and stage.client.comm_params.host.startswith("/dev/")
    assert stage.client.comm_params.host != emu.serial_port  # the driver is on the pair's other end


def test_stand_emulates_rtu_on_a_given_serial_line(tmp_path, no_threads_left) -> None:
    """``emulator: {serial_port: A}`` and ``serial_port: B``: the emulator on one end of a line, the driver on the other."""
    data = yaml.safe_load(RTU_STAND.read_text())
    table = data["devices"]["turntable"]["settings"]
    with PtyPair() as line:
        table["emulator"] = {**table["emulator"], "serial_port": line.a}
        del table["emulator"]["listen"]
        table["serial_port"] = line.b
        stand = tmp_path / "emu_modbus_line.yaml"
        stand.write_text(yaml.safe_dump(data, sort_keys=False))
        run = _grid_run(tmp_path, stand)
        assert run.emulator("turntable").serial_port == line.a
        assert run.devices["turntable"].client.comm_params.host == line.b
        assert line.dropped == 0


DRIVER_PORT = ("      transport: rtu ", "      serial_port: /dev/metrostand-other\n      transport: rtu ")


def test_emulator_port_that_does_not_open_is_a_device_fault(tmp_path, no_threads_left) -> None:
    text = RTU_STAND.read_text().replace("listen: pty,", "serial_port: /dev/metrostand-none,")
    stand = tmp_path / "emu.yaml"
    stand.write_text(text.replace(*DRIVER_PORT, 1))
    procedure = tmp_path / "grid.yaml"
    procedure.write_text(GRID)
    run = run_emulated(procedure, stand, tmp_path / "run.mcap")
    assert run.error is not None and run.error.device == "turntable"
    assert "cannot serve RTU on /dev/metrostand-none" in str(run.error)


@pytest.mark.parametrize("edit, field, at, message", [  # at: the text on the reported line
    (("transport: rtu ", "transport: tcp "), "transport", "transport: tcp", "expected one of 'rtu', got 'tcp'"),
    (("listen: pty,", "listen: pty, framer: socket,"), "emulator.framer", "framer: socket", "expected one of 'rtu', got 'socket'"),
    (("listen: pty,", "serial_port: /dev/ttyS0,"), "", "transport: rtu", "missing required field 'serial_port'"),
    (DRIVER_PORT, "emulator.listen", "listen: pty", "already names the driver's serial_port"),
    (("listen: pty,", "listen: ptty,"), "emulator.listen", "listen: ptty", "'ptty' does not match"),
    (("listen: pty,", "listen: pty, faults: [{kind: no_replie}],"), "emulator.faults[0].kind", "no_replie", "got 'no_replie'"),
    (("listen: pty,", "listen: pty, baud: 9600,"), "emulator.baud", "baud: 9600", "unknown key 'baud'"),
])
def test_bad_serial_emulator_settings_name_file_line_and_field(tmp_path, edit, field, at, message) -> None:
    text = RTU_STAND.read_text()
    assert edit[0] in text
    text = text.replace(*edit, 1)
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ValidationFailed) as err:
        load_stand(path, default_registry())
    (issue,) = err.value.issues
    line = text[:text.index(at)].count("\n") + 1
    assert (issue.file, issue.path, issue.line) == (str(path), "devices.turntable.settings" + (f".{field}" if field else ""), line)
    assert message in issue.message, issue


def test_an_rtu_reply_that_cannot_answer_the_request_is_a_late_one():
    """RTU has no transaction ids: what a reply tells (function, register count, address) must fit its request."""
    from pymodbus.pdu.register_message import ReadInputRegistersResponse, WriteSingleRegisterResponse

    from metrostand.plugins.modbus_turntable.driver import not_the_answer

    write = WriteSingleRegisterResponse(address=102, registers=[2])
    read = ReadInputRegistersResponse(address=100, registers=[0, 4500, 2])
    assert not_the_answer(write, "read_input_registers", (100,), {"count": 3}) == "function code 6, asked 4"
    assert not_the_answer(ReadInputRegistersResponse(registers=[2]), "read_input_registers", (102,), {"count": 3}) == \
        "1 registers, asked 3"
    assert not_the_answer(write, "write_register", (202, 2), {}) == "address 102, asked 202"
    assert not_the_answer(read, "read_input_registers", (100,), {"count": 3}) == ""
    assert not_the_answer(write, "write_register", (102, 2), {}) == ""
