"""Conformance kit for turntable plugins (built-in or third party).

In a test module::

    import pytest
    from metrostand.conformance import Rig, TurntableConformance, recording_context

    class TestMyTable(TurntableConformance):
        @pytest.fixture
        def rig(self):
            ctx, events = recording_context("table")
            emulator = MyEmulator(...); stage = my_factory({...}, ctx)
            yield Rig(stage, emulator.faults, events, reply_timeout_s=0.2)
            stage.close(); emulator.stop()

``Rig.faults`` is a :class:`FaultInjector` (the emulators' :class:`~metrostand.transport.emulation.FaultPlan`
is one). The kit checks identify, limits, move and query, stop mid-move, on-target and every fault kind; for a
stage with a rate mode (:class:`~metrostand.devices.RateStage`) also the rate read back on each axis within
``Rig.rate_accuracy_deg_s`` (give the emulator's stated accuracy), the refusal of a rate above the limit and
``stop()`` of spinning axes (skipped for a stage without one).
"""
from .kit import FaultInjector, Rig, TurntableConformance, recording_context

__all__ = ["FaultInjector", "Rig", "TurntableConformance", "recording_context"]
