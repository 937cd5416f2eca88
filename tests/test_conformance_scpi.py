"""The SCPI turntable passes the conformance kit against its emulator, over TCP (socket://) and over a pty."""
import pytest
import serial

from metrostand.conformance import Rig, TurntableConformance, recording_context
from metrostand.plugins.scpi_turntable.driver import ScpiTurntable
from metrostand.plugins.scpi_turntable.emulator import ScpiTurntableEmulator
from metrostand.transport.emulation import FaultPlan
from metrostand.transport.line_server import LineServer

# The driver's reply timeout T. The kit's late reply comes 1.5 T after its request: past the first wait, before
# the retry's answer, 0.5 T either side. The 75 ms margins of the 0.15 s used before were too thin on a loaded
# host (see test_hw_modbus_rtu_pty.py for the exchange times measured); 0.5 s gives 0.25 s.
REPLY_TIMEOUT_S = 0.5


@pytest.fixture(params=["tcp", "pty"])
def scpi_rig(request):
    emu = ScpiTurntableEmulator({"speed": 20.0, "settle_s": 0.05, "rate_noise_deg_s": 0.002})
    url = emu.start("pty" if request.param == "pty" else None)
    ctx, events = recording_context("scpi_table")
    stage = ScpiTurntable({"url": url, "timeout_s": REPLY_TIMEOUT_S, "stall_s": 0.3, "poll_s": 0.002}, ctx)
    # over a pty (no connection to drop) drop_connection is a lost answer (test_pty_drop_is_a_lost_answer)
    supports = frozenset({"no_reply", "delayed_reply", "corrupt", "protocol_error", "drop_connection", "stuck_axis", "interlock"})
    yield Rig(stage, emu.table.faults, events, reply_timeout_s=REPLY_TIMEOUT_S, supports=supports,
              rate_accuracy_deg_s=emu.rate_accuracy_deg_s)
    stage.close()
    emu.stop()


class TestScpiConformance(TurntableConformance):
    @pytest.fixture
    def rig(self, scpi_rig):
        return scpi_rig



def _served_after_fault(listen: str | None, kind: str) -> tuple[list[str], bytes]:
    """Two requests to a line server on ``listen``, the first hit by ``kind``: (the requests it served, the
    first thing to come back, b"" when the connection closed)."""
    seen: list[str] = []
    server = LineServer(lambda line, _: seen.append(line) or f"ok {line}", FaultPlan())
    url = server.start(listen)
    try:
        with serial.serial_for_url(url, timeout=5.0) as port:
            server.faults.inject(kind, 1)
            port.write(b"first\nsecond\n")
            try:
                answer = port.readline()
            except serial.SerialException:  # socket://: the server closed the connection
                answer = b""
        return seen, answer
    finally:
        server.stop()


@pytest.mark.parametrize("kind", ["no_reply", "drop_connection"])
def test_pty_drop_is_a_lost_answer(kind) -> None:
    """On a real pty (a serial line: no connection to drop) a dropped connection is a lost answer, as no_reply:
    the device serves the request, nothing comes back for it, the next request is answered."""
    assert _served_after_fault("pty", kind) == (["first", "second"], b"ok second\n")


def test_tcp_drop_closes_before_serving() -> None:
    """Over TCP a dropped connection closes before the request is served (the driver reconnects)."""
    assert _served_after_fault(None, "drop_connection") == ([], b"")
