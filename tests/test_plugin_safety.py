"""What the runtime does with a third-party plugin that is broken, clashes with another, or raises: one line naming the
plugin (and its device kind, device or analysis), never ``internal error`` of metrostand's own.

The plugins are real distributions on ``sys.path`` (a ``.dist-info`` with its entry points, as pip installs one), loaded by
the registry from their entry points like ``tests/vendor_plugin``; the commands run through the CLI's ``main``."""
from __future__ import annotations

import importlib.metadata as md
import textwrap
from pathlib import Path

import pytest

import metrostand.registry as registry_mod
from metrostand import cli
from metrostand.registry import Registry

ACME_KIND = '''
from metrostand.hooks import DeviceKind, hookimpl
from metrostand_acme import _make

SCHEMA = {schema}


@hookimpl
def metrostand_device_kinds():
    return [DeviceKind("turntable", "{kind}", _make, SCHEMA, "a copy of the ACME table", simulated=True, role="stage")]
'''
STAND = """name: acme_stand
devices:
  table: {{kind: turntable, plugin: {kind}, settings: {{model: AT-500}}}}
"""
PROCEDURE = "name: one_move\nsteps:\n  - move: {outer: 1}\n"


def distribution(root: Path, dist: str, entry_point: str, module: str, source: str) -> md.EntryPoint:
    """Install ``module`` (its ``source``) as distribution ``dist`` 1.0 with the ``metrostand`` entry point
    ``entry_point`` under ``root`` (on ``sys.path``); its entry point, as the registry finds it."""
    (root / f"{module}.py").write_text(textwrap.dedent(source))
    info = root / f"{dist.replace('-', '_')}-1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: 1.0\n")
    (info / "entry_points.txt").write_text(f"[metrostand]\n{entry_point} = {module}\n")
    (ep,) = [e for d in md.distributions(path=[str(root)]) if d.metadata["Name"] == dist for e in d.entry_points]
    return ep


def acme() -> md.EntryPoint:
    """tests/vendor_plugin's entry point (installed, or loaded from its folder)."""
    from plugin_packages import entry_point

    return entry_point("acme", "metrostand_acme", "vendor_plugin")


@pytest.fixture
def root(tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(tmp_path))
    acme().load()  # metrostand_acme importable for the copies
    return tmp_path


def _main(monkeypatch, capsys, reg: Registry, *argv: str) -> tuple[int, list[str]]:
    monkeypatch.setattr(registry_mod, "default_registry", lambda: reg)
    code = cli.main(list(argv))
    return code, capsys.readouterr().err.splitlines()


def _files(root: Path, kind: str) -> tuple[str, str]:
    (root / "stand.yaml").write_text(STAND.format(kind=kind))
    (root / "proc.yaml").write_text(PROCEDURE)
    return str(root / "proc.yaml"), str(root / "stand.yaml")


# -- 4: a settings schema that is no JSON schema ------------------------------------------------------------------
def test_a_settings_schema_that_is_no_json_schema_makes_its_plugin_broken(root, monkeypatch, capsys):
    ep = distribution(root, "tilt-table", "tilty", "tilty_plugin",
                      ACME_KIND.format(schema='{"type": "object", "properties": {"model": {"type": "strnig"}}}', kind="tilty"))
    reg = Registry(entry_points=[ep])
    code, err = _main(monkeypatch, capsys, reg, "plugins")
    assert code == 1
    assert err == ["BROKEN PLUGIN tilty  (tilt-table, tilty_plugin): device kind turntable/tilty: its settings schema is no "
                   "JSON schema (at schema.properties.model.type: 'strnig' is not valid under any of the given schemas)"]
    proc, stand = _files(root, "tilty")
    for argv in (["validate", stand], ["run", proc, "--stand", stand, "--out", str(root / "r.mcap")]):
        code, err = _main(monkeypatch, capsys, Registry(entry_points=[ep]), *argv)  # a fresh one: not verified by `plugins`
        assert code == 2 and len(err) == 1, err
        assert "stand.yaml:3:36: devices.table.plugin: device plugin 'turntable/tilty' comes from plugin tilty (tilt-table), which is " \
               "broken: device kind turntable/tilty: its settings schema is no JSON schema" in err[0], err
        assert err[0].endswith("— fix or uninstall that plugin (see `metrostand plugins`)"), err
    assert not (root / "r.mcap").exists()


# -- 12: clashes ----------------------------------------------------------------------------------------------------
def test_two_plugins_providing_one_device_kind_are_refused_at_use_naming_both(root, monkeypatch, capsys):
    schema = '{"type": "object"}'
    one = distribution(root, "acme-turntable", "acme_one", "acme_one", ACME_KIND.format(schema=schema, kind="twin"))
    two = distribution(root, "acme-clone", "acme_two", "acme_two", ACME_KIND.format(schema=schema, kind="twin"))
    reg = Registry(entry_points=[one, two])
    both = "plugin acme_one (acme-turntable 1.0) and plugin acme_two (acme-clone 1.0)"
    code, err = _main(monkeypatch, capsys, reg, "plugins")
    assert code == 1 and err == [f"CLASH device kind turntable/twin: provided by {both}, so neither is used — uninstall one"]
    proc, stand = _files(root, "twin")
    for argv in (["validate", stand], ["run", proc, "--stand", stand, "--out", str(root / "r.mcap")]):
        code, err = _main(monkeypatch, capsys, reg, *argv)
        assert code == 2 and err == [f"metrostand {argv[0]}: {stand}:3:36: devices.table.plugin: device plugin 'turntable/twin' is "
                                     f"provided by {both}: metrostand uses neither — uninstall one of them (see `metrostand plugins`)"]
    assert not (root / "r.mcap").exists()


def test_an_entry_point_name_two_distributions_use_is_one_line_naming_both(root, monkeypatch, capsys):
    vendor = acme()  # before the other is on sys.path under the same name
    other = distribution(root, "acme-turntable", "acme", "acme_other", ACME_KIND.format(schema='{"type": "object"}', kind="other"))
    reg = Registry(entry_points=[vendor, other])
    code, err = _main(monkeypatch, capsys, reg, "plugins")
    first = vendor.dist.name if vendor.dist else "?"
    assert code == 1 and err == [f"BROKEN PLUGIN acme  (acme-turntable, acme_other): its entry point name 'acme' (distribution "
                                 f"acme-turntable 1.0) is taken by metrostand_acme of distribution {first}: one of the two must "
                                 "rename its entry point or be uninstalled"]


# -- 5, 6, 7, 13: a sensor plugin whose code misbehaves ---------------------------------------------------------------
TILTY = '''
import numpy as np

from metrostand.hooks import Analysis, DeviceKind, Measurement, hookimpl
from metrostand.devices import AxisLimits, Identity
from metrostand.readings import Reading
from metrostand.transport.stage import AxisReading, PolledStage
from metrostand_inclino.device import SimInclinometer


def _misbehaving(blocks, mode):
    (r,) = blocks
    if mode == "key_error":
        raise KeyError("tilt_offset")
    if mode == "typo":
        return [Reading(r.t_s, {"tlit": r.values["tilt"], "temperature": r.values["temperature"]}, r.counter)]
    if mode == "strings":
        return [Reading(r.t_s, {"tilt": ["x"] * len(r), "temperature": r.values["temperature"]}, r.counter)]
    if mode == "nan":
        return [Reading(r.t_s, {"tilt": np.full(len(r), np.nan), "temperature": np.full(len(r), np.nan)}, r.counter)]
    return blocks


def make(settings, ctx):
    mode = settings.pop("misbehave", "")
    if mode == "type_error":
        raise TypeError("TiltSensor.__init__() missing 1 required positional argument: 'port'")
    if mode == "none":
        return None
    sensor = SimInclinometer(settings, ctx)
    real = sensor.capture
    sensor.capture = lambda n: _misbehaving(real(n), mode)
    return sensor


class GarbledTable(PolledStage):  # its controller's position replies are scaled wrong
    def __init__(self, ctx):
        super().__init__(ctx.name, ("outer",), {"outer": AxisLimits(-90, 90)}, clock=ctx.clock)

    def _start(self, axis, target_deg): ...
    def _read(self, axis): return AxisReading(99999999.0, moving=False, at_rest=True)
    def _halt(self, axis): ...
    def identify(self): return Identity("acme", "garbled")


class HalfTable:  # a stage without stop and on_target
    name, axes, limits = "half", ("outer",), {}

    def identify(self): ...
    def move_to(self, targets): ...
    def position(self): return {"outer": 0.0}


def numpy_result(points, ctx):
    tilt = np.array([0.25, 0.75])
    return {"mean_deg": np.float64(tilt.mean()), "tilts_deg": tilt[:2], "undefined": np.float64("nan"),
            "measurements": {"tilt_mean_deg": np.float64(tilt.mean())}}


def raising(points, ctx):
    raise ValueError("singular matrix")


@hookimpl
def metrostand_device_kinds():
    return [DeviceKind("inclinometer", "tilty", make, {"type": "object"}, "a tilt sensor", simulated=True, role="sensor"),
            DeviceKind("inclinometer", "tilty_own_role", make, {"type": "object"}, "a tilt sensor", simulated=True, role="tilt"),
            DeviceKind("turntable", "half", lambda s, ctx: HalfTable(), {"type": "object"}, "half a table", simulated=True),
            DeviceKind("turntable", "garbled", lambda s, ctx: GarbledTable(ctx), {"type": "object"}, "wrong replies", simulated=True),
            DeviceKind("turntable", "no_role", lambda s, ctx: __import__("metrostand_acme")._make(s, ctx), {"type": "object"},
                       "the ACME table, its DeviceKind declaring no role", simulated=True)]


@hookimpl
def metrostand_analyses():
    return [Analysis("tilt_numpy", "calibrator", numpy_result, "numpy values in its result",
                     measurements=(Measurement("tilt_mean_deg", "deg"),)),
            Analysis("tilt_raising", "calibrator", raising, "raises")]
'''
TILT_STAND = """name: tilt_stand
devices:
  table:
    kind: turntable
    plugin: {table}
    settings:
      axes:
        outer: {{min_deg: -90, max_deg: 90, max_rate_deg_s: 20, max_accel_deg_s2: 50, settle_s: 0.1}}
  tilt:
    kind: inclinometer
    plugin: {sensor}
    settings: {{mounted_on: table, rate_hz: 200, misbehave: {mode}}}
"""
TILT_PROCEDURE = """name: tilt_once
steps:
  - move: {outer: 10}
  - capture: {frames: 5}
  - analysis: {name: {analysis}, json: tilt.json}
"""
FAULT = "(teardown done: table stopped, run log closed)"
BUG = "— a bug in that plugin: run again with --debug for the traceback and report it to the plugin's author"
TILTY_NAME = "plugin tilty (tilt-sensor 1.0)"


@pytest.fixture
def tilty(root):
    """A registry with the sim plugin, the inclinometer example (the device tilty wraps) and the tilty distribution."""
    from plugin_packages import entry_point

    inclino = entry_point("inclino", "metrostand_inclino", "inclinometer_plugin")
    inclino.load()
    sim = [ep for ep in md.entry_points(group="metrostand") if ep.name == "sim"]
    return [*sim, inclino, distribution(root, "tilt-sensor", "tilty", "tilty", TILTY)]


def _run(root, monkeypatch, capsys, eps, mode="", analysis="tilt_numpy", table="sim", sensor="tilty", command="run",
         procedure=TILT_PROCEDURE):
    (root / "stand.yaml").write_text(TILT_STAND.format(table=table, sensor=sensor, mode=mode or "''"))
    (root / "proc.yaml").write_text(procedure.replace("{analysis}", analysis))
    argv = [command, str(root / "proc.yaml"), "--stand", str(root / "stand.yaml"), "--out", str(root / "r.mcap")]
    monkeypatch.setattr(registry_mod, "default_registry", lambda: Registry(entry_points=eps))
    code = cli.main(argv)
    out, err = capsys.readouterr()
    return code, out, err.splitlines()


@pytest.mark.parametrize("mode, what", [
    ("type_error", "its factory raised TypeError: TiltSensor.__init__() missing 1 required positional argument: 'port'"),
    ("none", "its factory returned None, which lacks capture, describe, identify, name of a sensor (metrostand.devices)"),
])
def test_a_factory_that_fails_is_one_line_naming_plugin_and_device(tilty, root, monkeypatch, capsys, mode, what):
    code, out, err = _run(root, monkeypatch, capsys, tilty, mode)
    assert code == 1 and err == [f"metrostand run: {TILTY_NAME}, device 'tilt' (inclinometer/tilty), {what} "
                                 f"(while the stand was built: nothing moved) {BUG}"]


def test_a_stage_without_the_protocol_methods_is_refused_when_the_stand_is_built(tilty, root, monkeypatch, capsys):
    code, out, err = _run(root, monkeypatch, capsys, tilty, table="half")
    assert code == 1 and err == ["metrostand run: plugin tilty (tilt-sensor 1.0), device 'table' (turntable/half), its factory "
                                 "returned HalfTable, which lacks on_target, stop of a stage (metrostand.devices) (while the "
                                 f"stand was built: nothing moved) {BUG}"]
    assert not (root / "r.mcap").exists()


def test_a_turntable_kind_declaring_no_role_is_a_stage(tilty, root, monkeypatch, capsys):
    code, out, err = _run(root, monkeypatch, capsys, tilty, table="no_role")
    assert code == 0, err


def test_a_capture_that_raises_is_one_line_naming_plugin_device_and_the_teardown(tilty, root, monkeypatch, capsys):
    from metrostand.runlog import RunLogReader

    code, out, err = _run(root, monkeypatch, capsys, tilty, "key_error")
    assert code == 1 and err == [f"metrostand run: {TILTY_NAME}, device 'tilt' (inclinometer/tilty), capture raised KeyError: "
                                 f"'tilt_offset' {FAULT} {BUG}"]
    events = [e["event"] for e in RunLogReader(root / "r.mcap").iter_topic("/procedure/events")]
    assert events[-2:] == ["fault", "teardown"]


@pytest.mark.parametrize("mode, what", [
    ("typo", "channel(s) tlit not in the sensor's describe() (temperature, tilt)"),  # the device named once
    ("strings", "channel 'tilt': values that are no float64 numbers (could not convert string to float: 'x')"),
    ("nan", "every value of channel(s) 'tilt', 'temperature' is NaN: the reading holds no measurement"),
])
def test_readings_that_are_no_measurement_are_a_device_fault_naming_the_channel(tilty, root, monkeypatch, capsys, mode, what):
    code, out, err = _run(root, monkeypatch, capsys, tilty, mode)
    assert code == 4 and err == [f"device fault: tilt: {what} {FAULT}"]


def test_numpy_values_of_an_analysis_are_written_as_json_numbers_and_nan_as_null(tilty, root, monkeypatch, capsys):
    import json

    code, out, err = _run(root, monkeypatch, capsys, tilty)
    assert code == 0, (out, err)
    doc = json.loads((root / "r" / "tilt.json").read_text())
    assert isinstance(doc["mean_deg"], float) and len(doc["tilts_deg"]) == 2 and doc["undefined"] is None
    assert doc["measurements"]["tilt_mean_deg"] == doc["mean_deg"]


def test_an_analysis_that_raises_is_named_with_its_error_in_the_printed_verdict(tilty, root, monkeypatch, capsys):
    code, out, err = _run(root, monkeypatch, capsys, tilty, analysis="tilt_raising")
    assert code == 7, err
    lines = out.splitlines()
    assert lines[0] == "measurement  value  unit  limit  outcome", out  # it measures nothing
    assert lines[1] == "ERROR: analysis tilt_raising raised ValueError: singular matrix (step steps[2].analysis)", out
    assert lines[2].startswith("verdict: ERROR")


def test_a_device_no_replay_could_rebuild_is_warned_of_at_run_start(tilty, root, monkeypatch, capsys):
    code, out, err = _run(root, monkeypatch, capsys, tilty, sensor="tilty_own_role", procedure=PROCEDURE)
    assert code == 0, (out, err)
    assert err == ["metrostand run: warning: device 'tilt': no replay device for inclinometer/tilty_own_role (role tilt): its plugin "
                   "provides none (metrostand_replay_factories) and no plugin provides one for the role "
                   "— the run goes on, but `metrostand replay` will refuse its run log"]


def test_an_absurd_stage_reading_is_called_implausible_not_stuck(tilty, root, monkeypatch, capsys):
    code, out, err = _run(root, monkeypatch, capsys, tilty, table="garbled")
    assert code == 4 and err == ["device fault: table: axis outer gives an implausible reading 99999999.000000 deg (limits [-90, 90] "
                                 "deg, target 10.0 deg): check the controller's position scaling and units (teardown done: table "
                                 "stopped, run log closed)"]


# -- 9: a run log no plugin handles -----------------------------------------------------------------------------------
@pytest.mark.parametrize("command", [["export", "{log}", "{out}"], ["calibrate", "{log}", "--json", "{out}.json"]])
def test_a_run_log_no_plugin_handles_says_so_and_what_to_register(tilty, root, monkeypatch, capsys, command):
    code, out, err = _run(root, monkeypatch, capsys, tilty)
    assert code == 0, err
    multifov = [ep for ep in md.entry_points(group="metrostand") if ep.name == "multifov"]  # the generic commands' plugin
    monkeypatch.setattr(registry_mod, "default_registry", lambda: Registry(entry_points=[*tilty, *multifov]))
    argv = [a.format(log=root / "r.mcap", out=root / "ds") for a in command]
    assert cli.main(argv) == 2
    assert capsys.readouterr().err.splitlines() == [
        f"metrostand {argv[0]}: {root / 'r.mcap'}: no plugin handles runlog:turntable or runlog:inclinometer for {argv[0]} — install "
        f"the plugin of the run's sensor type, or register a DataHandler('{argv[0]}', 'runlog:inclinometer', run) "
        "(docs/adding-a-sensor-type.md §7)"]
