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
