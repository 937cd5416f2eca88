"""Plugins: a third-party package adds a turntable kind and runs a procedure; broken plugins are named."""
from __future__ import annotations

import importlib.metadata as md
import subprocess
import sys
from pathlib import Path

import pytest

import engine_fakes
from plugin_packages import entry_point
from metrostand.hooks import MessageCommand, StepType, hookimpl
from metrostand.plugins.multifov.spots import point_uv
from metrostand.registry import Registry
from metrostand.session import run_procedure

HERE = Path(__file__).parent


def _vendor_entry_point() -> md.EntryPoint:
    return entry_point("acme", "metrostand_acme", "vendor_plugin")


def test_vendor_turntable_runs_a_procedure(tmp_path):
    builtin = [ep for ep in md.entry_points(group="metrostand") if ep.name in ("sim", "multifov")]  # multifov: select_fov
    reg = Registry(extra_plugins=[engine_fakes], entry_points=[_vendor_entry_point(), *builtin])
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
    reader = RunLogReader(out)
    captures = [reader.readings(t, d)[2] for t, _, d in reader.messages if t == "/sensor/sensor/readings"]
    assert captures[0][0].t_s.tolist() == [7.5]


class _Chime:
    """A third-party step type that emits its own message command ``chime`` (like bluesky's register_command)."""

    rung: list[tuple[int, int | None]] = []
    torn_down: list[str] = []

    @staticmethod
    @hookimpl
    def metrostand_step_types():
        def compile(body, ctx):
            yield ctx.msg("chime", times=ctx.eval(body["times"]))
        return [StepType("chime", {"type": "object", "required": ["times"]}, compile, "ring the stand's chime")]

    @staticmethod
    @hookimpl
    def metrostand_message_commands():
        def run(runner, m):
            runner.clock.sleep(0.5 * m.args["times"])
            _Chime.rung.append((m.args["times"], runner.current.seq if runner.current else None))
            runner.event("chime", times=m.args["times"])

        def plan(m, check):
            if m.args["times"] > 3:
                check.refuse(m, f"the chime rings at most 3 times, asked {m.args['times']}")
            return 0.5 * m.args["times"]

        return [MessageCommand("chime", run, plan, teardown=lambda runner: _Chime.torn_down.append(runner.result.status))]


CHIME = """name: chime
parameters:
  times: {type: int, default: 2}
steps:
  - chime: {times: "${times}"}
  - track:
      points: [{outer: 0, middle: 0, inner: 0}]
      do:
        - chime: {times: 1}
        - capture: {frames: 1}
"""


def test_a_plugin_command_runs_is_planned_refused_and_torn_down(tmp_path):
    from metrostand.plan import LimitViolation
    from metrostand.runlog import RunLogReader

    reg = Registry(extra_plugins=[engine_fakes, _Chime])
    proc = tmp_path / "chime.yaml"
    proc.write_text(CHIME)
    stand = HERE / "engine_files/stand_fake_3fov.yaml"
    plan, _ = run_procedure(proc, stand, registry=reg, dry_run=True, seed=1, echo=lambda s: None)
    assert plan.violations == [] and plan.duration_s >= 1.5  # 2 + 1 chimes of 0.5 s
    _Chime.rung.clear(), _Chime.torn_down.clear()
    result, out = run_procedure(proc, stand, registry=reg, out=tmp_path / "r.mcap", seed=1, echo=lambda s: None)
    assert _Chime.rung == [(2, None), (1, 0)] and _Chime.torn_down == ["completed"]
    assert [e["times"] for e in RunLogReader(out).iter_topic("/procedure/events") if e["event"] == "chime"] == [2, 1]
    with pytest.raises(LimitViolation, match=r"chime.yaml:5:\d+: step steps\[0\]\.chime: the chime rings at most 3 times, asked 5"):
        run_procedure(proc, stand, registry=reg, sets={"times": 5}, dry_run=True, seed=1, echo=lambda s: None)
    _Chime.rung.clear()
    with pytest.raises(LimitViolation):
        run_procedure(proc, stand, registry=reg, sets={"times": 5}, out=tmp_path / "no.mcap", seed=1, echo=lambda s: None)
    assert _Chime.rung == []  # refused before anything ran


def test_a_message_command_no_plugin_handles_is_refused_before_the_run(tmp_path):
    from metrostand.plan import LimitViolation

    reg = Registry(extra_plugins=[engine_fakes, _ExtraStep])
    proc = tmp_path / "p.yaml"
    proc.write_text(CHIME)
    with pytest.raises(Exception, match="unknown step type 'chime'"):
        run_procedure(proc, HERE / "engine_files/stand_fake_3fov.yaml", registry=reg, dry_run=True, seed=1, echo=lambda s: None)

    class _OnlyStep:
        metrostand_step_types = _Chime.metrostand_step_types

    reg = Registry(extra_plugins=[engine_fakes, _OnlyStep])
    with pytest.raises(LimitViolation, match="no installed plugin handles the message command 'chime'"):
        run_procedure(proc, HERE / "engine_files/stand_fake_3fov.yaml", registry=reg, dry_run=True, seed=1, echo=lambda s: None)


def test_the_format_of_data_picks_a_plugin_entry_the_same_way_for_every_table(tmp_path):
    """``formats.first_known``: a data set's ``format:`` line, else the first kind of a run log's stand a table has
    (``metrostand calibrate``'s handlers, ``metrostand budget``'s models); a stand read already is not read again."""
    from metrostand.formats import first_known
    from metrostand.runlog import RunLog

    table = {"calibrate/imu-dataset/1": "imu data set", "calibrate/runlog:imu": "imu", "calibrate/runlog:turntable": "stage"}
    (tmp_path / "ds.yaml").write_text("format: imu-dataset/1\n")
    (tmp_path / "other.yaml").write_text("format: other/1\n")
    (tmp_path / "none.yaml").write_text("name: no format line\n")
    assert first_known(tmp_path / "ds.yaml", table, "calibrate/") == "imu data set"
    assert first_known(tmp_path / "other.yaml", table, "calibrate/") is None
    assert first_known(tmp_path / "none.yaml", table, "calibrate/") is None
    log = RunLog(tmp_path / "r.mcap")
    log.attach("stand", b"devices:\n  light: {kind: light}\n  table: {kind: turntable}\n  unit: {kind: imu}\n")
    log.close()
    assert first_known(tmp_path / "r.mcap", table, "calibrate/") == "stage"  # the stand file's order
    assert first_known(tmp_path / "r.mcap", table, "calibrate/", stand=b"devices: {unit: {kind: imu}}\n") == "imu"
    assert first_known(tmp_path / "r.mcap", {"runlog:imu": 1}) == 1 and first_known(tmp_path / "r.mcap", {}) is None


_OPENED: list[str] | None = None  # while a list: the paths Python opens (an audit hook stays once added: it looks only then)


def _record_open(event: str, args: tuple) -> None:
    if _OPENED is not None and event == "open" and isinstance(args[0], (str, Path)):
        _OPENED.append(str(args[0]))


def test_a_descriptor_of_a_format_no_command_takes_is_read_once_and_refused_at_its_format_key(tmp_path, capsys):
    """``formats.handler``: the descriptor is read once (not again for the error and its line), and the error points
    at the ``format:`` key's line and column wherever it stands (here an indented mapping after a comment)."""
    global _OPENED
    from metrostand import cli

    desc = tmp_path / "other.yaml"
    desc.write_text("# a data set of another tool\n  name: theirs\n  format: other-dataset/1\n")
    sys.addaudithook(_record_open)
    _OPENED = []
    try:
        code = cli.main(["calibrate", str(desc), "--json", str(tmp_path / "c.json")])
    finally:
        opened, _OPENED = _OPENED, None
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and err == [f"metrostand calibrate: {desc}:3:3: format: 'other-dataset/1' is no data set format that "
                                 "calibrate takes (known: imu-dataset/1, multifov-dataset/1) — give a data set of a known "
                                 "format, or install the plugin that reads other-dataset/1"], err
    assert opened.count(str(desc)) == 1, opened
