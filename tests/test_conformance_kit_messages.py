"""The conformance kit fails broken turntable plugins with a message saying what the driver or plugin did wrong.

Broken variants of the example hardware plugin (tests/vendor_line_plugin) on its real emulator: a driver that
gives up without retrying (``retries: 0``), a settings schema with a typo, a device kind without the ``stage``
role, a factory whose device lacks ``stop`` and ``on_target``. Each runs the kit's own test method.
"""
from types import SimpleNamespace

import pytest

from metrostand.conformance import PluginRig, Rig, TurntableConformance, TurntablePluginConformance, recording_context
from metrostand.hooks import DeviceKind
from metrostand.registry import Registry
from plugin_packages import entry_point

KESTREL = entry_point("kestrel", "metrostand_kestrel", "vendor_line_plugin")
SETTINGS = {"timeout_s": 0.3, "poll_s": 0.002, "emulator": {"speed": 20, "settle_s": 0.05}}


def failure(call) -> str:
    """The message a kit test fails with."""
    with pytest.raises((AssertionError, pytest.fail.Exception)) as info:
        call()
    return str(info.value)


class Bare:
    """A Kestrel table seen without ``stop`` and ``on_target`` (what a half-written driver hands the engine)."""

    def __init__(self, stage):
        self.identify, self.move_to, self.position, self.close = stage.identify, stage.move_to, stage.position, stage.close
        self.axes, self.limits = stage.axes, stage.limits


def registry_with(*kinds: DeviceKind) -> Registry:
    return Registry(extra_plugins=[SimpleNamespace(__name__="broken_kinds", metrostand_device_kinds=lambda: list(kinds))],
                    entry_points=[KESTREL])


def test_a_driver_without_retries_is_told_to_retry():
    from metrostand_kestrel.driver import KestrelTurntable
    from metrostand_kestrel.emulator import KestrelEmulator

    emu = KestrelEmulator({"speed": 20, "settle_s": 0.05})
    ctx, events = recording_context("kestrel_table")
    stage = KestrelTurntable("kestrel_table", {"url": emu.start(), "timeout_s": 0.2, "retries": 0}, ctx)
    try:
        text = failure(lambda: TurntableConformance().test_persistent_no_reply_raises(Rig(stage, emu.faults, events)))
    finally:
        stage.close()
        emu.stop()
    assert "gave up on a silent controller without retrying" in text and "retries >= 1" in text, text


def test_plugin_faults_are_named():
    import metrostand_kestrel

    good = metrostand_kestrel.metrostand_device_kinds()[0]
    typo = DeviceKind("turntable", "typo", good.factory, {"type": "object", "properties": {"url": {"type": "strnig"}}}, role="stage")
    norole = DeviceKind("turntable", "norole", good.factory, good.settings_schema)  # a turntable is a stage by default
    wrong = DeviceKind("turntable", "wrong", good.factory, good.settings_schema, role="light")
    bare = DeviceKind("turntable", "bare", lambda s, ctx: Bare(good.factory(s, ctx)), good.settings_schema, role="stage")
    reg = registry_with(norole, wrong, bare)  # a broken schema breaks its whole plugin: the typo in one of its own
    kit = TurntablePluginConformance()
    text = failure(lambda: kit.test_settings_schema_is_a_json_schema(PluginRig(registry_with(typo), "typo", SETTINGS)))
    assert "turntable/typo: its settings schema is no JSON schema (at schema.properties.url.type" in text, text
    kit.test_device_kind_is_a_stage(PluginRig(reg, "norole", SETTINGS))
    text = failure(lambda: kit.test_device_kind_is_a_stage(PluginRig(reg, "wrong", SETTINGS)))
    assert "has role 'light': give role='stage'" in text, text
    text = failure(lambda: kit.test_emulator_block_builds_a_stage_stopped_with_it(PluginRig(reg, "bare", SETTINGS)))
    assert "returned Bare, which lacks stop, on_target" in text, text
    text = failure(lambda: kit.test_settings_example_validates(PluginRig(reg, "kestrel", {**SETTINGS, "speed": 3})))
    assert "example settings of turntable/kestrel break its own schema" in text and "'speed'" in text, text
