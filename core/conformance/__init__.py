"""Conformance kit for turntable plugins (built-in or third party); docs/writing-a-driver.md walks through it.

In a test module::

    import pytest
    from metrostand.conformance import PluginRig, Rig, TurntableConformance, TurntablePluginConformance, recording_context

    class TestMyTable(TurntableConformance):
        @pytest.fixture
        def rig(self):
            ctx, events = recording_context("table")
            emulator = MyEmulator(...); stage = my_factory({...}, ctx)
            yield Rig(stage, emulator.faults, events, reply_timeout_s=0.2)
            stage.close(); emulator.stop()

    class TestMyTablePlugin(TurntablePluginConformance):
        @pytest.fixture
        def plugin_rig(self):
            return PluginRig(registry, "mytable", {"limits": {...}, "emulator": {"speed": 20}})

``Rig.faults`` is a :class:`FaultInjector` (the emulators' :class:`~metrostand.transport.emulation.FaultPlan`
is one). :class:`TurntableConformance` checks the stage: identify, limits, move and query, stop mid-move,
on-target and every fault kind; for a stage with a rate mode (:class:`~metrostand.devices.RateStage`) also the
rate read back on each axis within ``Rig.rate_accuracy_deg_s`` (give the emulator's stated accuracy), the
refusal of a rate above the limit and ``stop()`` of spinning axes (skipped for a stage without one).
:class:`TurntablePluginConformance` checks what the plugin wires around it: the device kind (role, settings
schema, the example settings), the ``emulator:`` block and a short run replayed through its replay factory.
Every failure says what the driver or plugin did wrong.
"""
from .kit import FaultInjector, Rig, TurntableConformance, recording_context
from .plugin import PluginRig, TurntablePluginConformance

__all__ = ["FaultInjector", "PluginRig", "Rig", "TurntableConformance", "TurntablePluginConformance", "recording_context"]
