"""The emulators' fault plan: a fault held for the next counter request hits the frames counted from that request."""
import pytest

from metrostand.transport.emulation import Fault, FaultPlan


def _hits(plan: FaultPlan, frames: int) -> list[list[str]]:
    return [list(plan.take()) for _ in range(frames)]


def test_a_fault_on_request_counts_its_frames_from_the_request():
    plan = FaultPlan()
    plan.inject_on_request("no_reply", 1, after=2)
    assert _hits(plan, 5) == [[]] * 5  # frames before the request: not hit, not counted
    plan.counter_requested()
    assert _hits(plan, 4) == [[], [], ["no_reply"], []]
    plan.counter_requested()  # armed once: a later request arms nothing
    assert _hits(plan, 4) == [[]] * 4 and plan.log == [("no_reply", {})]


def test_clear_drops_a_fault_held_for_the_request():
    plan = FaultPlan()
    plan.inject_on_request("corrupt")
    plan.inject_on_request("no_reply")
    plan.clear("corrupt")
    plan.counter_requested()
    assert _hits(plan, 2) == [["no_reply"], []]


def test_only_a_frame_fault_waits_for_a_request():
    with pytest.raises(ValueError, match="'interlock' is no fault of a frame"):
        FaultPlan().inject_on_request("interlock")


def test_hits_carry_the_delay_with_its_default():
    plan = FaultPlan([{"kind": "delayed_reply"}, {"kind": "delayed_reply", "after": 1, "delay_s": 0.2}])
    assert plan.take().delay_s == 0.5  # no delay_s given: the default
    assert plan.take().delay_s == 0.2
    assert plan.take().delay_s is None  # nothing hit


def test_a_stream_frame_as_its_faults_leave_it():
    from metrostand.transport.emulation import Hits
    from metrostand.transport.stream_link import StreamLink

    link, delays, frame = StreamLink("test"), [], b"\x01\x02\x03\x04"  # not started: no TCP client to drop
    faults = lambda *kinds, **params: Hits({k: Fault(k, params=params) for k in kinds})  # noqa: E731
    assert link.faulted(faults(), frame, -3, delays.append) == frame
    assert link.faulted(faults("corrupt"), frame, -3, delays.append) == b"\x01\x58\x03\x04"
    assert link.faulted(faults("delayed_reply", delay_s=0.3), frame, 0, delays.append) == frame and delays == [0.3]
    # a lost frame is not delayed: no_reply, and drop_connection with no connection to drop
    assert link.faulted(faults("no_reply", "delayed_reply"), frame, 0, delays.append) is None
    assert link.faulted(faults("drop_connection", "delayed_reply"), frame, 0, delays.append) is None
    assert delays == [0.3]
