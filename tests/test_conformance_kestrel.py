"""The example third-party hardware plugin (tests/vendor_line_plugin, docs/writing-a-driver.md) passes the
conformance kit: its driver against its emulator over TCP (socket://) and a pty, and what it wires around the
driver (device kind, settings schema, ``emulator:`` block, a short run replayed through its replay factory).

The package registers through its entry point (``kestrel``), installed or not; core knows nothing of it.
"""
import pytest

from metrostand.conformance import PluginRig, Rig, TurntableConformance, TurntablePluginConformance, recording_context
from metrostand.registry import Registry
from plugin_packages import entry_point

LIMITS = {"outer": {"min_deg": -90, "max_deg": 90, "max_rate_deg_s": 20, "max_accel_deg_s2": 50},
          "middle": {"min_deg": -90, "max_deg": 90, "max_rate_deg_s": 20, "max_accel_deg_s2": 50},
          "inner": {"min_deg": -170, "max_deg": 170, "max_rate_deg_s": 30, "max_accel_deg_s2": 60}}
REPLY_TIMEOUT_S = 0.5  # the kit's late reply comes 1.5 timeouts after its request (see test_conformance_scpi.py)
KESTREL = entry_point("kestrel", "metrostand_kestrel", "vendor_line_plugin")  # installed, or from tests/vendor_line_plugin


@pytest.fixture(scope="module")
def registry() -> Registry:
    return Registry(entry_points=[KESTREL])


class TestKestrelConformance(TurntableConformance):
    @pytest.fixture(params=["tcp", "pty"])
    def rig(self, request):
        from metrostand_kestrel.driver import KestrelTurntable
        from metrostand_kestrel.emulator import KestrelEmulator

        emu = KestrelEmulator({"speed": 20, "settle_s": 0.05, "limits": LIMITS})
        url = emu.start("pty" if request.param == "pty" else None)
        ctx, events = recording_context("kestrel_table")
        stage = KestrelTurntable("kestrel_table", {"url": url, "limits": LIMITS, "timeout_s": REPLY_TIMEOUT_S,
                                                   "poll_s": 0.002, "stall_s": 0.3}, ctx)
        yield Rig(stage, emu.faults, events, reply_timeout_s=REPLY_TIMEOUT_S, rate_accuracy_deg_s=emu.table.rate_accuracy_deg_s + 5e-7)
        stage.close()
        emu.stop()


class TestKestrelPlugin(TurntablePluginConformance):
    @pytest.fixture
    def plugin_rig(self, registry):
        return PluginRig(registry, "kestrel", {"limits": LIMITS, "timeout_s": 1.0, "poll_s": 0.002, "stall_s": 0.5,
                                               "emulator": {"speed": 20, "settle_s": 0.05}})
