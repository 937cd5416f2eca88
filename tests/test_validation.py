"""Broken stand and procedure files: every message names the file, the line and the field."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

import engine_fakes
from metrostand.procedure import load_procedure
from metrostand.registry import Registry
from metrostand.session import prepare
from metrostand.stand import load_stand
from metrostand.validation import ValidationFailed

FILES = Path(__file__).parent / "engine_files"
STAND = (FILES / "stand_fake_3fov.yaml").read_text()
PROC = (FILES / "small_grid.yaml").read_text()


@pytest.fixture(scope="module")
def reg() -> Registry:
    return Registry(extra_plugins=[engine_fakes])


def _line_of(text: str, needle: str) -> int:
    return next(i for i, line in enumerate(text.splitlines(), 1) if needle in line)


def _fail(fn, path: Path, text: str, reg: Registry) -> str:
    path.write_text(text)
    with pytest.raises(ValidationFailed) as ei:
        fn(path, reg)
    return str(ei.value)


def test_bad_yaml_syntax(tmp_path, reg):
    text = PROC.replace("  - light: {on: false}", "  - light: {on: false")
    msg = _fail(load_procedure, tmp_path / "p.yaml", text, reg)
    assert msg.startswith(f"{tmp_path / 'p.yaml'}:")
    assert "YAML syntax error" in msg
    assert int(msg.split(":")[1]) >= _line_of(text, "{on: false")


def test_unknown_key_in_stand(tmp_path, reg):
    text = STAND.replace("    plugin: sim\n    settings:", "    plugin: sim\n    setings: {}\n    settings:", 1)
    msg = _fail(load_stand, tmp_path / "s.yaml", text, reg)
    line = _line_of(text, "setings")
    assert f"s.yaml:{line}:5: devices.turntable.setings: unknown key 'setings'" in msg


def test_wrong_type_in_step(tmp_path, reg):
    text = PROC.replace("- light: {on: false}", "- light: {on: false, level: bright}")
    msg = _fail(load_procedure, tmp_path / "p.yaml", text, reg)
    assert f"p.yaml:{_line_of(text, 'bright')}:" in msg
    assert "steps[2].light.level" in msg


def test_missing_required_field(tmp_path, reg):
    text = PROC.replace("half_width_deg: \"${half_width_deg}\", ", "")
    msg = _fail(load_procedure, tmp_path / "p.yaml", text, reg)
    assert f"p.yaml:{_line_of(text, '- grid:')}:" in msg
    assert "steps[1].loop.steps[1].grid: missing required field 'half_width_deg'" in msg


def test_unknown_plugin(tmp_path, reg):
    text = STAND.replace("plugin: fake_star", "plugin: no_such_plugin")
    msg = _fail(load_stand, tmp_path / "s.yaml", text, reg)
    assert f"s.yaml:{_line_of(text, 'no_such_plugin')}:13: devices.sensor.plugin: unknown device plugin 'star_sensor/no_such_plugin'" in msg


def test_settings_fail_plugin_schema(tmp_path, reg):
    text = STAND.replace("max_rate_deg_s: 30,", "max_rate_deg_s: fast,")
    msg = _fail(load_stand, tmp_path / "s.yaml", text, reg)
    assert f"s.yaml:{_line_of(text, 'fast')}:" in msg
    assert "devices.turntable.settings.axes.inner.max_rate_deg_s: expected number, got str 'fast'" in msg


def test_unknown_step_type(tmp_path, reg):
    text = PROC.replace("- checkpoint:", "- chekpoint:")
    msg = _fail(load_procedure, tmp_path / "p.yaml", text, reg)
    assert f"p.yaml:{_line_of(text, 'chekpoint')}:11: steps[1].loop.steps[2].chekpoint: unknown step type 'chekpoint'" in msg


def test_unknown_device_in_step(tmp_path, reg):
    text = PROC.replace("- light: {on: false}", "- light: {on: false, source: laser}")
    (tmp_path / "s.yaml").write_text(STAND)
    (tmp_path / "p.yaml").write_text(text)
    with pytest.raises(ValidationFailed) as ei:
        prepare(tmp_path / "p.yaml", tmp_path / "s.yaml", reg)
    assert f"p.yaml:{_line_of(text, 'laser')}:" in str(ei.value)
    assert "steps[2].light: no light device 'laser'" in str(ei.value)


def test_unknown_and_mistyped_set(tmp_path, reg):
    (tmp_path / "p.yaml").write_text(PROC)
    proc = load_procedure(tmp_path / "p.yaml", reg)
    with pytest.raises(ValidationFailed) as ei:
        proc.resolve(["framez=3", "frames=many"])
    msg = str(ei.value)
    assert f"p.yaml:{_line_of(PROC, 'parameters:')}:" in msg and "--set framez: unknown parameter" in msg
    assert f"p.yaml:{_line_of(PROC, 'frames:')}:" in msg and "--set frames: expected int, got str 'many'" in msg
    assert proc.resolve(["frames=7", "fovs=[2, 3]"])["fovs"] == [2, 3]


def test_bad_default_and_expression(tmp_path, reg):
    text = PROC.replace("frames: {type: int, default: 3, min: 1}", "frames: {type: int, default: 2.5, min: 1}")
    msg = _fail(load_procedure, tmp_path / "p.yaml", text, reg)
    assert f"p.yaml:{_line_of(text, 'default: 2.5')}:" in msg and "parameters.frames.default: expected int" in msg
    text = PROC.replace('frames: "${frames}"', 'frames: "${framez}"')
    (tmp_path / "s.yaml").write_text(STAND)
    (tmp_path / "p.yaml").write_text(text)
    with pytest.raises(ValidationFailed) as ei:
        prepare(tmp_path / "p.yaml", tmp_path / "s.yaml", reg)
    assert "steps[1].loop.steps[1].grid: unknown name 'framez'" in str(ei.value)


def test_validate_command_reports_and_accepts(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(PROC.replace("name: small_grid", "name: [small]"))
    # small_grid's analysis is the test plugin's (not installed for the command): a file of installed parts is ok
    r = subprocess.run([sys.executable, "-m", "metrostand.cli", "validate", str(bad), str(FILES / "track_only.yaml")],
                       capture_output=True, text=True)
    assert r.returncode == 2  # bad input: one line per problem, status 2
    assert f"{bad}:1:7: name: expected string" in r.stderr
    assert "track_only.yaml: ok, procedure 'track_only'" in r.stdout


def test_schema_error_and_unknown_plugin_are_reported_together(tmp_path, reg):
    """A misspelt key elsewhere in the file does not hide an unknown plugin (nor the reverse)."""
    text = STAND.replace("plugin: fake_star", "plugin: no_such_plugin")
    text = text.replace("    plugin: sim\n    settings:", "    plugin: sim\n    setings: {}\n    settings:", 1)
    msg = _fail(load_stand, tmp_path / "s.yaml", text, reg)
    assert f"s.yaml:{_line_of(text, 'setings')}:5: devices.turntable.setings: unknown key 'setings'" in msg
    assert f"s.yaml:{_line_of(text, 'no_such_plugin')}:13: devices.sensor.plugin: unknown device plugin 'star_sensor/no_such_plugin'" in msg
    assert msg.index("setings") < msg.index("no_such_plugin")  # in file order


def _after(text: str, marker: str, old: str, new: str) -> str:
    """``text`` with the first ``old`` after ``marker`` replaced."""
    i = text.index(marker)
    return text[:i] + text[i:].replace(old, new, 1)


def test_nominal_section_is_checked_by_its_analysis_schema(tmp_path, reg):
    text = _after(STAND, "nominal:", "f_mm: 64.4, x0_px: 1024", "f_mm: -1, x0_px: 1024")
    msg = _fail(load_stand, tmp_path / "s.yaml", text, reg)
    line = _line_of(text, "f_mm: -1")
    assert f"s.yaml:{line}:" in msg and "nominal.multifov.sensor.fovs[0].f_mm" in msg and "-1" in msg


def test_unknown_nominal_section_names_the_known_ones(tmp_path, reg):
    text = STAND.replace("nominal:\n  multifov:", "nominal:\n  multifox:", 1)
    msg = _fail(load_stand, tmp_path / "s.yaml", text, reg)
    assert f"s.yaml:{_line_of(text, 'multifox')}:" in msg and "nominal.multifox" in msg and "(known: imu, multifov)" in msg


def test_old_dataset_nominal_key_is_read_with_a_deprecation_saying_how_to_rewrite(tmp_path, reg):
    from metrostand.stand import DeprecatedStandKey

    old = STAND.replace("nominal:\n  multifov:\n", "dataset_nominal:\n", 1)
    old = "\n".join(line[2:] if line.startswith("    ") and i > _line_of(old, "dataset_nominal:") - 1 else line
                    for i, line in enumerate(old.splitlines()))
    path = tmp_path / "old.yaml"
    path.write_text(old)
    with pytest.warns(DeprecatedStandKey, match=rf"old.yaml:{_line_of(old, 'dataset_nominal')}: dataset_nominal is deprecated: "
                                                 r"write it as 'nominal: \{multifov: ...\}'"):
        spec = load_stand(path, reg)
    assert spec.nominal("multifov") == load_stand(FILES / "stand_fake_3fov.yaml", reg).nominal("multifov")
    bad = _after(old, "dataset_nominal:", "f_mm: 64.4, x0_px: 1024", "f_mm: -1, x0_px: 1024")
    with pytest.warns(DeprecatedStandKey):
        msg = _fail(load_stand, path, bad, reg)
    assert f"old.yaml:{_line_of(bad, 'f_mm: -1')}:" in msg and "dataset_nominal.sensor.fovs[0].f_mm" in msg
