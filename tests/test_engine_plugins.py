"""Plugins: a third-party package adds a turntable kind and runs a procedure; broken plugins are named."""
from __future__ import annotations

import importlib.metadata as md
import subprocess
import sys
from pathlib import Path

import pytest

import engine_fakes
from metrostand.hooks import StepType, hookimpl
from metrostand.plugins.multifov.spots import point_uv
from metrostand.readings import decode_capture
from metrostand.registry import Registry
from metrostand.session import run_procedure

HERE = Path(__file__).parent
VENDOR = HERE / "vendor_plugin"


def _vendor_entry_point() -> md.EntryPoint:
    try:
        return next(ep for ep in md.entry_points(group="metrostand") if ep.name == "acme")
    except StopIteration:  # not installed: load it from the source tree, as pip would
        sys.path.insert(0, str(VENDOR))
        return md.EntryPoint("acme", "metrostand_acme", "metrostand")


def test_vendor_turntable_runs_a_procedure(tmp_path):
    reg = Registry(extra_plugins=[engine_fakes], entry_points=[_vendor_entry_point(),
                                                                next(ep for ep in md.entry_points(group="metrostand") if ep.name == "sim")])
    assert reg.device_kind("turntable", "acme").description.startswith("ACME")
    stand = tmp_path / "acme.yaml"
    stand.write_text((HERE / "engine_files/stand_fake_3fov.yaml").read_text().replace(
        "    plugin: sim\n    settings:\n      axes:", "    plugin: acme\n    settings: {model: AT-500}\n    unused:\n      axes:", 1
    ).replace("    unused:\n", "    description: |\n").replace("        outer: {", "        o: {").replace("        middle: {", "        m: {").replace("        inner: {", "        i: {"))
    result, out = run_procedure(HERE / "engine_files/small_grid.yaml", stand, registry=reg, out=tmp_path / "run.mcap",
                                sets={"fovs": [1], "half_width_deg": 0.5, "step_deg": 0.5, "frames": 1}, seed=1, echo=lambda s: None)
    assert len(result.points) == 9 and point_uv(result.points[0]).shape == (1, 2)
    from metrostand.runlog import RunLogReader
    assert '"vendor": "ACME"' in RunLogReader(out).metadata["devices"]["turntable"]


def test_installed_vendor_plugin_is_listed():
    try:
        md.distribution("metrostand-acme")
    except md.PackageNotFoundError:
        pytest.skip("metrostand-acme is not installed (pip install -e tests/vendor_plugin)")
    r = subprocess.run([sys.executable, "-m", "metrostand.cli", "plugins"], capture_output=True, text=True)
    assert "acme  (metrostand-acme 0.3.1, metrostand_acme)" in r.stdout
    assert "device kinds: turntable/acme" in r.stdout
    assert "sim  (metrostand" in r.stdout and "core  (metrostand" in r.stdout


def test_broken_plugin_is_reported_by_name(tmp_path, monkeypatch, capsys):
    (tmp_path / "kaputt_plugin.py").write_text("raise ImportError('needs libfoo.so.3')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    reg = Registry(entry_points=[md.EntryPoint("kaputt", "kaputt_plugin", "metrostand")])
    assert [(f.name, f.error) for f in reg.failures] == [("kaputt", "ImportError: needs libfoo.so.3")]
    import metrostand.registry as registry_mod
    from metrostand.cli import main

    monkeypatch.setattr(registry_mod, "default_registry", lambda: reg)
    assert main(["plugins"]) == 1
    assert "BROKEN PLUGIN kaputt  (?, kaputt_plugin): ImportError: needs libfoo.so.3" in capsys.readouterr().err


class _ExtraStep:
    """A third-party step type registered the way core's are."""

    @staticmethod
    @hookimpl
    def metrostand_step_types():
        def compile(body, ctx):
            for _ in range(body["times"]):
                yield ctx.msg("sleep", seconds=body["seconds"])
        return [StepType("dwell", {"type": "object", "required": ["times", "seconds"]}, compile, "wait several times")]


def test_a_plugin_adds_a_step_type(tmp_path):
    reg = Registry(extra_plugins=[engine_fakes, _ExtraStep])
    proc = tmp_path / "p.yaml"
    proc.write_text("name: dwell\nsteps:\n  - dwell: {times: 3, seconds: 2.5}\n  - capture: {frames: 1}\n")
    result, out = run_procedure(proc, HERE / "engine_files/stand_fake_3fov.yaml", registry=reg, out=tmp_path / "r.mcap", seed=1)
    from metrostand.runlog import RunLogReader
    captures = [decode_capture(d)[2] for t, _, d in RunLogReader(out).messages if t == "/sensor/sensor/readings"]
    assert captures[0][0].t_s.tolist() == [7.5]
