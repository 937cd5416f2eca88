"""The CANopen CiA 402 turntable passes the conformance kit against in-process drives on a virtual CAN bus."""
import itertools
import struct
import time

import pytest

from metrostand.conformance import Rig, TurntableConformance, recording_context
from metrostand.plugins.canopen_turntable.driver import CanopenTurntable
from metrostand.plugins.canopen_turntable.emulator import CanopenTurntableEmulator

_channels = itertools.count()


@pytest.fixture
def canopen_rig():
    channel = f"conformance-{next(_channels)}"
    emu = CanopenTurntableEmulator({"speed": 20.0, "settle_s": 0.05, "channel": channel, "rate_noise_deg_s": 0.002})
    conn = emu.start()
    ctx, events = recording_context("can_table")
    stage = CanopenTurntable({**conn, "timeout_s": 0.1, "stall_s": 0.3, "poll_s": 0.002}, ctx)
    yield Rig(stage, emu.table.faults, events, reply_timeout_s=0.1, rate_accuracy_deg_s=emu.rate_accuracy_deg_s)
    stage.close()
    emu.stop()


class TestCanopenConformance(TurntableConformance):
    @pytest.fixture
    def rig(self, canopen_rig):
        return canopen_rig


def test_emcy_is_a_fault(canopen_rig):
    """protocol_error as EMCY: the drive faults, the driver logs the EMCY and the move raises naming it."""
    from metrostand.status import DeviceError

    rig = canopen_rig
    status = rig.stage.move_to({"outer": 30.0})
    rig.faults.inject("protocol_error", 1, emcy=True)  # hits the next poll, mid-move
    with pytest.raises(DeviceError, match="EMCY 0x8611"):
        status.wait(5)
    assert any(k == "emcy" and f["code"] == "0x8611" for k, f in rig.events)
    rig.stage.move_to({"outer": 3.0}).wait(5)  # the next move resets the fault
    assert rig.stage.on_target()


def test_socketcan_vcan_needs_a_kernel_interface():
    can = pytest.importorskip("can")
    try:
        bus = can.Bus(interface="socketcan", channel="vcan0")
    except Exception as exc:  # noqa: BLE001 - any failure means no vcan here
        pytest.skip(f"socketcan vcan0 not available on this machine: {type(exc).__name__}: {exc}")
    bus.shutdown()


def test_each_response_is_recorded_before_the_next_request(canopen_rig, monkeypatch):
    """The run log files a frame received under the request before it (what replay feeds back after that request).
    The relay is held 50 ms before it queues each frame, as a loaded host may preempt python-can's notifier thread
    between its listeners: every SDO response must still come before the next request in the raw record."""
    from metrostand.plugins.canopen_turntable.driver import Relay

    queue_frame = Relay.__call__

    def slow(self, msg):
        time.sleep(0.05)
        queue_frame(self, msg)

    monkeypatch.setattr(Relay, "__call__", slow)
    rig = canopen_rig
    raw = rig.stage.ctx.raw
    del raw[:]
    for _ in range(3):
        rig.stage.position()
    rig.stage.relay.flush()
    kinds = ["tx" if d == "tx" else "sdo" if 0x580 <= struct.unpack(">I", b[:4])[0] < 0x600 else "other" for d, b in raw]
    sdo = [k for k in kinds if k != "other"]
    assert len(sdo) >= 18 and sdo == ["tx", "sdo"] * (len(sdo) // 2), sdo
