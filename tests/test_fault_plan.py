"""The emulators' fault plan: a fault held for the next counter request hits the frames counted from that request."""
import pytest

from metrostand.transport.emulation import FaultPlan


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
