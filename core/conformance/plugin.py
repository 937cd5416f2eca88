"""The conformance checks of what a turntable plugin wires around its stage object (pytest).

:class:`~metrostand.conformance.kit.TurntableConformance` checks the driver; this checks the plugin as a stand
file uses it: its :class:`~metrostand.hooks.DeviceKind` (role ``stage``, a valid JSON schema that accepts the
example settings), its ``emulator:`` block (the factory starts the emulator and builds a stage on it, stopped
with the device) and, when the plugin registers a :class:`~metrostand.hooks.ReplayFactory`, a short run
replayed through it: the driver re-reads the recorded bytes and writes the same requests again. In a test
module::

    class TestMyTablePlugin(TurntablePluginConformance):
        @pytest.fixture
        def plugin_rig(self):
            return PluginRig(registry, "mytable", {"limits": {...}, "emulator": {"speed": 20}})
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
import yaml

from ..devices import RotaryStage
from ..hooks import DeviceKind
from ..registry import PluginError
from .kit import recording_context

STAGE_API = ("identify", "move_to", "position", "stop", "on_target", "close", "axes", "limits")
"""What the engine calls on a stage (metrostand.devices.RotaryStage, and close)."""


@dataclass
class PluginRig:
    """A turntable plugin as a stand file names it: ``plugin`` (``turntable/<plugin>`` in ``registry``) and an
    example of its ``settings`` with an ``emulator:`` block; ``moves``: the targets (deg) of the short run."""

    registry: Any
    plugin: str
    settings: dict[str, Any]
    moves: list[dict[str, float]] = field(default_factory=lambda: [{"outer": 2.0}, {"outer": -1.5}])

    @property
    def key(self) -> str:
        return f"turntable/{self.plugin}"

    def kind(self) -> DeviceKind:
        """The plugin's device kind; one the registry refuses (a broken schema, a clash) fails the test with its reason."""
        try:
            return self.registry.device_kind("turntable", self.plugin)
        except PluginError as exc:
            pytest.fail(str(exc))


class TurntablePluginConformance:
    """Subclass (as ``Test...``) and provide a ``plugin_rig`` fixture returning a :class:`PluginRig`."""

    def test_device_kind_is_a_stage(self, plugin_rig: PluginRig) -> None:
        kind = plugin_rig.kind()
        assert kind.device_role == "stage", \
            f"DeviceKind {plugin_rig.key} has role {kind.device_role!r}: give role='stage', or steps find no stage to move"

    def test_settings_schema_is_a_json_schema(self, plugin_rig: PluginRig) -> None:
        """The registry checks the schema when the kind is looked up (``Registry._verified``): a broken one fails
        :meth:`PluginRig.kind` with the registry's reason, as it refuses a stand naming the kind."""
        plugin_rig.kind()

    def test_settings_example_validates(self, plugin_rig: PluginRig) -> None:
        import jsonschema

        validator = jsonschema.Draft202012Validator(plugin_rig.kind().settings_schema)
        issues = [f"{'/'.join(map(str, e.absolute_path)) or '(top)'}: {e.message}" for e in validator.iter_errors(plugin_rig.settings)]
        assert not issues, f"the example settings of {plugin_rig.key} break its own schema: {'; '.join(issues)}"

    def test_emulator_block_builds_a_stage_stopped_with_it(self, plugin_rig: PluginRig) -> None:
        if "emulator" not in plugin_rig.settings:
            pytest.skip("the example settings have no emulator: block")
        ctx, events = recording_context("table")
        stage = plugin_rig.kind().factory(dict(plugin_rig.settings), ctx)
        try:
            missing = [name for name in STAGE_API if not hasattr(stage, name)]
            assert not missing and isinstance(stage, RotaryStage), \
                f"the factory of {plugin_rig.key} returned {type(stage).__name__}, which lacks {', '.join(missing)} (metrostand.devices.RotaryStage)"
            assert ctx.on_close, (f"the emulator: block of {plugin_rig.key} started nothing that stops with the stand: register "
                                  "the emulator's stop in ctx.on_close (metrostand.transport.emulation.with_requested_emulator does)")
            target = plugin_rig.moves[0]
            stage.move_to(target).wait(20.0)
            got = stage.position()
            assert all(abs(got[a] - v) <= 1e-3 for a, v in target.items()), f"moved to {target} on the emulator, at {got}"
        finally:
            stage.close()
            for stop in reversed(ctx.on_close):
                stop()

    def test_short_run_replays_through_its_replay_factory(self, plugin_rig: PluginRig, tmp_path: Path) -> None:
        from ..replay import replay
        from ..runlog import RunLogReader
        from ..session import run_procedure

        factory = plugin_rig.registry.replay_factory(plugin_rig.key, "stage")
        if factory.device_kind != plugin_rig.key:
            pytest.skip(f"{plugin_rig.key} registers no replay factory: its runs replay through core's generic stage")
        stand, proc = tmp_path / "stand.yaml", tmp_path / "moves.yaml"
        stand.write_text(yaml.safe_dump({"name": "conformance", "devices": {"table": {
            "kind": "turntable", "plugin": plugin_rig.plugin, "settings": plugin_rig.settings}}}))
        proc.write_text(yaml.safe_dump({"name": "moves", "steps": [{"move": m} for m in plugin_rig.moves]}))
        _, log = run_procedure(proc, stand, registry=plugin_rig.registry, out=tmp_path / "run.mcap", seed=1, echo=lambda s: None)
        sent = lambda path: [d["hex"] for d in RunLogReader(path).iter_topic("/transport/table/bytes") if d["dir"] == "tx"]  # noqa: E731
        assert sent(log), f"a run of {plugin_rig.key} logged no transport bytes: record each through ctx.record_bytes (LineTransport does)"
        rep = replay(log, registry=plugin_rig.registry, out=tmp_path / "replay.mcap")
        assert rep.divergence is None, f"a run of {len(plugin_rig.moves)} moves does not replay through {plugin_rig.key}'s replay factory: {rep.divergence}"
        assert sent(tmp_path / "replay.mcap") == sent(log), "the replayed driver wrote other requests than the run's"
