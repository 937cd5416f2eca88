"""Non-finite and out-of-range values in stand and procedure files are refused before anything moves.

Every comparison with NaN is false, so a NaN limit used to vanish (the stage went past it) and a NaN setting
failed deep in a run; they are refused where the file is read (file:line:col), the limit checks refuse a
non-finite limit or target themselves, and a light level outside the LightSource's 0..1 is refused by the
procedure's checks, which ``validate`` runs as ``run`` does.
"""
from __future__ import annotations

import math
from pathlib import Path

import pytest

from metrostand import cli
from metrostand.devices import AxisLimits
from metrostand.limits import parse_limits
from metrostand.messages import Msg
from metrostand.plan import make_plan
from metrostand.stand import effective_limits
from metrostand.validation import Marks

REPO = Path(__file__).resolve().parents[1]
PROC = REPO / "procedures" / "multi_fov_calibration.yaml"
STAND = REPO / "procedures" / "stands" / "sim_paper_3fov.yaml"


def _edit(path: Path, old: str, new: str, out: Path) -> Path:
    text = path.read_text()
    assert old in text
    out.write_text(text.replace(old, new, 1))
    return out


def _main(argv: list[str], capsys) -> tuple[int, str, str]:
    code = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def _validate_refuses(file: Path, where: str, capsys) -> None:
    """``validate FILE`` exits 2 with one line, at ``where`` (``:line:col: field: what``) in ``file``."""
    code, _, err = _main(["validate", file], capsys)
    assert code == 2 and f"{file}{where}" in err and len(err.splitlines()) == 1, err


def _run_refuses(proc: Path, stand: Path, sets: list[str], text: str, tmp_path: Path, capsys) -> None:
    """``run`` exits 2 saying ``text``, without a traceback, before anything moved: no run log."""
    log = tmp_path / "run.mcap"
    code, _, err = _main(["run", proc, "--stand", stand, *(a for s in sets for a in ("--set", s)), "--out", log], capsys)
    assert code == 2 and text in err and "Traceback" not in err, err
    assert not log.exists()  # nothing moved, no run log


@pytest.mark.parametrize("old,new,where", [
    ("outer: {min_deg: -60, max_deg: 60,", "outer: {min_deg: -60, max_deg: .nan,", ":40:36: safety.turntable.outer.max_deg: nan is not a finite"),
    ("outer: {min_deg: -90, max_deg: 90,", "outer: {min_deg: -90, max_deg: .nan,", ":12:40: devices.turntable.settings.axes.outer.max_deg: nan is not"),
    ("exposure_s: 0.1", "exposure_s: .nan", ":23:19: devices.sensor.settings.exposure_s: nan is not a finite number"),
    ("half_width: 0.7", "half_width: .inf", ":59:47: uncertainty.inputs[0].half_width: inf is not a finite number"),
])
def test_a_non_finite_stand_value_is_refused_by_validate_and_run(old, new, where, tmp_path, capsys):
    stand = _edit(STAND, old, new, tmp_path / "stand.yaml")
    _validate_refuses(stand, where, capsys)
    _run_refuses(PROC, stand, ["half_width_deg=40", "step_deg=5"], where, tmp_path, capsys)


def test_a_nan_safety_limit_does_not_vanish_from_the_effective_limits():
    """Defence in depth: the narrower of a limit and NaN is NaN (``min(60, nan)`` would be 60), which no target passes."""
    lim = effective_limits({"outer": AxisLimits(-90.0, 90.0)}, {"outer": {"max_deg": math.nan}})["outer"]
    assert math.isnan(lim.max_deg) and not lim.finite()
    assert not lim.contains(0.0) and not AxisLimits(-math.inf, math.inf).contains(70.0)
    assert not AxisLimits(-60.0, 60.0).contains(math.nan)


@pytest.mark.parametrize("limits,target,text", [
    (AxisLimits(-60.0, math.nan), 70.0, "axis outer has soft limits [-60, nan] deg that are not finite numbers, so no target "
                                        "can be checked: fix the limits (the stand file's or the device's own)"),
    (AxisLimits(-60.0, math.inf), 70.0, "axis outer has soft limits [-60, inf] deg that are not finite numbers, so no target "
                                        "can be checked: fix the limits (the stand file's or the device's own)"),
    (AxisLimits(-60.0, 60.0), math.nan, "axis outer target nan deg is not a finite number"),
])
def test_the_plan_refuses_a_non_finite_limit_or_target(limits, target, text):
    plan = make_plan([Msg("move", "turntable", {"targets": {"outer": target}}, "steps[0].move")], {"turntable": {"outer": limits}})
    assert [str(v) for v in plan.violations] == [f"step steps[0].move: stage 'turntable' {text}"]


def test_the_plan_refuses_a_rate_against_a_nan_rate_limit():
    msgs = [Msg("move", "t", {"targets": {"outer": 0.0}}, "steps[0].move"), Msg("rate_start", "t", {"rates": {"outer": 5.0}}, "steps[1].rate")]
    plan = make_plan(msgs, {"t": {"outer": AxisLimits(-60.0, 60.0, max_rate_deg_s=math.nan)}})
    assert any("rate 5 deg/s above the limit of nan deg/s" in str(v) for v in plan.violations)


@pytest.mark.parametrize("entry", [{"max": math.nan, "unit": "px"}, {"min": -math.inf, "unit": "px"}, {"max_abs": math.inf, "unit": "px"},
                                   {"within": [0.0, math.nan], "unit": "px"}])
def test_a_non_finite_measurement_limit_is_refused(entry):
    limits, issues = parse_limits({"spot_px": entry}, Marks("sheet.yaml"), ("limits",))
    assert not limits and [i.message for i in issues] == ["a limit and its guard band must be finite numbers (leave a side out for "
                                                          "no limit there)"]


def test_a_non_finite_data_sheet_value_is_refused(tmp_path, capsys):
    sheet = tmp_path / "sheet.yaml"
    sheet.write_text("name: s\nlimits:\n  spot_px: {max: .inf, unit: px}\n")
    _validate_refuses(sheet, ":3:18: limits.spot_px.max: inf is not a finite number", capsys)


@pytest.mark.parametrize("old,new,where", [
    ("light: {on: true, level: 1.0}", "light: {on: true, level: .nan}", ":18:30: steps[0].light.level: nan is not a finite number"),
    ("light: {on: true, level: 1.0}", "light: {on: true, level: 7.0}", ":18:30: steps[0].light.level: 7.0 is greater than the maximum of 1"),
    ("name: multifov_calibration", "name: multifov_calibraton", ":32:22: steps[3].analysis.name: unknown analysis 'multifov_calibraton'"),
])
def test_a_bad_procedure_value_is_refused_by_validate_as_by_run(old, new, where, tmp_path, capsys):
    proc = _edit(PROC, old, new, tmp_path / "proc.yaml")
    _validate_refuses(proc, where, capsys)
    _run_refuses(proc, STAND, ["half_width_deg=0"], where, tmp_path, capsys)


def test_a_light_level_from_an_expression_is_checked_before_anything_moves(tmp_path, capsys):
    proc = _edit(PROC, "light: {on: true, level: 1.0}", 'light: {on: true, level: "${level}"}', tmp_path / "proc.yaml")
    _edit(proc, "parameters:\n", "parameters:\n  level: {type: float, default: 1.0}\n", proc)
    _run_refuses(proc, STAND, ["level=7", "half_width_deg=0"],
                 "steps[0].light: level: expected a relative output in 0..1 (metrostand.devices.LightSource), got 7", tmp_path, capsys)


def test_validate_of_a_procedure_alone_says_what_needs_the_stand(capsys):
    code, out, _ = _main(["validate", PROC], capsys)
    assert code == 0 and "need the stand: --stand STAND" in out


@pytest.mark.parametrize("old,new,where", [
    ('frames: "${frames}"', "frames: -2", ":27:21: steps[1].loop.steps[1].grid.frames: -2 is less than the minimum of 1"),
    ('settle_s: "${settle_s}"', "settle_s: -1", ":28:23: steps[1].loop.steps[1].grid.settle_s: -1 is less than the minimum of 0"),
    ('test_every: "${test_every}"', "test_every: -1", ":29:25: steps[1].loop.steps[1].grid.test_every: -1 is less than the minimum of 0"),
])
def test_a_point_value_out_of_its_range_is_refused_by_validate(old, new, where, tmp_path, capsys):
    _validate_refuses(_edit(PROC, old, new, tmp_path / "proc.yaml"), where, capsys)


def test_a_frame_count_from_an_expression_is_checked_before_anything_moves(tmp_path, capsys):
    """A parameter without a ``min`` gives ``frames: -2``: refused when compiled (it used to be a device fault mid-run)."""
    proc = _edit(PROC, 'frames: "${frames}"', 'frames: "${frames - 3}"', tmp_path / "proc.yaml")
    _run_refuses(proc, STAND, ["frames=1", "half_width_deg=0"],
                 "steps[1].loop.steps[1].grid: frames: expected an integer >= 1, got -2", tmp_path, capsys)
