"""Drivers against scripted byte dialogues: the exact bytes written are asserted, the replies scripted."""
import pytest

from metrostand.conformance import recording_context
from metrostand.plugins.scpi_turntable.driver import ScpiTurntable
from metrostand.plugins.star_simulator.driver import StarSimulator
from metrostand.status import DeviceError
from metrostand.transport.scripted import ScriptedPort, ScriptMismatch, dialogue_from_records
from metrostand.transport.serial_line import LineTransport


def _io(dialogue, name="dut", retries=1):
    ctx, events = recording_context(name)
    port = ScriptedPort(dialogue)
    return LineTransport("scripted://", ctx, timeout_s=0.01, retries=retries, opener=lambda: port), port, ctx, events


def test_scpi_move_poll_and_stop_bytes():
    io, port, ctx, _ = _io([
        (b"*idn?;*stb?\n", b"ACME,T3,42,2.1;0\n"),
        (b":mode 1,pos;:dem:pos 1,10.500000;*stb?\n", b"0\n"),
        (b":read:pos? 1;:read:stat? 1;*stb?\n", b"3.250000;1;0\n"),
        (b":read:pos? 1;:read:stat? 1;*stb?\n", b"10.500000;2;0\n"),
        (b":mode:rate 1;:dem:rate 1,0;*stb?\n", b"0\n"),
    ])
    stage = ScpiTurntable({"axes": {"outer": 1}, "poll_s": 0.0}, ctx, transport=io)
    assert stage.identify().serial == "42"
    stage.move_to({"outer": 10.5}).wait(1)
    stage.stop()  # its one axis, outer
    assert port.done


def test_scpi_error_bit_reads_error_queue():
    io, port, ctx, _ = _io([(b":mode 2,pos;:dem:pos 2,1.000000;*stb?\n", b"4\n"),
                            (b":syst:err?\n", b'-221,"Settings conflict; interlock open"\n')])
    stage = ScpiTurntable({}, ctx, transport=io)
    with pytest.raises(DeviceError, match="interlock open"):
        stage.move_to({"middle": 1.0})


def test_garbled_reply_is_retried_then_fails_with_device_name():
    io, port, ctx, events = _io([(b":read:pos? 3;:read:stat? 3;*stb?\n", b"1.0;x;0\n"),
                                 (b":read:pos? 3;:read:stat? 3;*stb?\n", b"12;2;0\n")], name="table7")
    stage = ScpiTurntable({"axes": {"inner": 3}}, ctx, transport=io)
    with pytest.raises(DeviceError, match="table7.*garbled"):
        stage.position()
    assert [k for k, _ in events] == ["retry"]


def test_stale_input_is_flushed_before_a_command():
    io, port, ctx, _ = _io([(b":outp 1;*stb?\n", b"0\n"), (b":outp?;:lev?;*stb?\n", b"1;0.2500;0\n")])
    light = StarSimulator({}, ctx, transport=io)
    light.set_on(True)
    port.arrive(b"0;0.9999;0\n")  # a late reply to an earlier command
    assert light.state().level == 0.25
    assert (("rx", b"0;0.9999;0\n")) in ctx.raw


def test_unexpected_bytes_are_named():
    io, port, ctx, _ = _io([(b":outp 0;*stb?\n", b"0\n")])
    with pytest.raises(ScriptMismatch, match="outp 1"):
        StarSimulator({}, ctx, transport=io).set_on(True)


def test_recorded_bytes_replay_through_the_driver():
    """The replay seam: raw bytes of a session become a script the same driver code re-parses."""
    io, port, ctx, _ = _io([(b":outp?;:lev?;*stb?\n", b"1;0.5000;0\n")] * 2)
    light = StarSimulator({}, ctx, transport=io)
    first = [light.state(), light.state()]
    io2, port2, ctx2, _ = _io(dialogue_from_records(ctx.raw))
    again = [StarSimulator({}, ctx2, transport=io2).state() for _ in range(2)]
    assert again == first and port2.done
