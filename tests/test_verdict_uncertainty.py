"""Measurements with their uncertainty through the real engine: U = k u beside the value in the verdict table,
the run log's records and JUnit ("U unknown" where the producer reports none); ``guard_band: U`` (ILAC-G8 §4.2.2,
w = U) narrows each value's acceptance zone by its own U, is refused at its file:line:col for a measurement that
declares no uncertainty, fails a value whose U leaves no acceptance zone and is an error where U is unknown."""
from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import yaml

import verdict_plugin
from verdict_support import STAND, fixed_value, procedure, run
from metrostand import cli
from metrostand.limits import Limit
from metrostand.procedure import load_procedure
from metrostand.registry import Registry
from metrostand.runlog import RunLogReader
from metrostand.session import run_procedure
from metrostand.validation import ValidationFailed
from metrostand.verdict import judge, table

HERE = Path(__file__).parent
REPO = HERE.parent
GUARD_U = {"guard_band": "U", "decision_rule": "guarded_acceptance"}


@pytest.fixture(scope="module")
def registry() -> Registry:
    return Registry(extra_plugins=[verdict_plugin])


def offset(verdict: dict) -> dict:
    (m,) = [m for m in verdict["measurements"] if m["name"] == "offset_mm"]
    return m


def test_guard_band_u_narrows_by_each_values_own_u_and_a_fixed_w_stays_as_it_was():
    by_u = Limit("x", "mm", -3.0, 3.0, "guarded_acceptance", by_u=True)
    fixed = Limit("x", "mm", -3.0, 3.0, "guarded_acceptance", 0.5)
    # w = U = k u: u 0.2 mm, k 2 -> acceptance [-2.6, 2.6]; u 0.3 -> [-2.4, 2.4]
    for value, u, by_u_outcome in ((2.5, 0.2, "pass"), (2.6, 0.2, "pass"), (2.7, 0.2, "fail"), (2.5, 0.3, "fail"),
                                   (-2.61, 0.2, "fail"), (3.2, 0.01, "fail")):
        assert judge("x", "mm", value, by_u, uncertainty={"u": u, "k": 2.0}).outcome == by_u_outcome, (value, u)
    # the fixed w ignores the reported U: acceptance [-2.5, 2.5] whatever u is
    assert [judge("x", "mm", v, fixed, uncertainty={"u": 5.0}).outcome for v in (2.5, 2.51)] == ["pass", "fail"]
    assert judge("x", "mm", 2.51, fixed).outcome == "fail"
    # several values: each its own U; the verdict names the one with the smallest margin to its own zone
    v = judge("x", "mm", {"a": 2.0, "b": 2.3}, by_u, uncertainty={"u": {"a": 0.6, "b": 0.1}, "k": 2.0})
    assert (v.outcome, v.worst) == ("fail", "[a]") and "U = 1.2 (k = 2)" in v.message and "accept -1.8 ≤ x ≤ 1.8" in v.message
    assert v.uncertainty == {"u": {"a": 0.6, "b": 0.1}, "k": 2.0, "U": {"a": 1.2, "b": 0.2}}


def test_u_beyond_half_the_tolerance_zone_fails_saying_no_value_can_be_accepted_and_unknown_u_is_an_error():
    by_u = Limit("x", "mm", 0.0, 1.0, "guarded_acceptance", by_u=True)
    v = judge("x", "mm", 0.5, by_u, uncertainty={"u": 0.3, "k": 2.0})  # 2U = 1.2 > 1: no acceptance zone
    assert v.outcome == "fail" and "2U exceeds the tolerance zone" in v.message and "cannot show conformity" in v.message
    assert judge("x", "mm", 0.5, by_u, uncertainty={"u": 0.24, "k": 2.0}).outcome == "pass"  # [0.48, 0.52]
    one_sided = Limit("x", "mm", None, 1.0, "guarded_acceptance", by_u=True)
    assert judge("x", "mm", -5.0, one_sided, uncertainty={"u": 2.0}).outcome == "pass"  # x ≤ 1 − 4: still a zone
    for unc in (None, {"u": None}, {"u": float("nan")}, {"u": -0.1}, {"u": {"a": 0.1}}):
        v = judge("x", "mm", {"a": 0.5, "b": 0.5} if isinstance(unc and unc["u"], dict) else 0.5, by_u, uncertainty=unc)
        assert v.outcome == "error" and "U unknown" in v.message, unc


def test_table_run_log_and_junit_show_u_beside_the_value(tmp_path, registry):
    xmlschema = pytest.importorskip("xmlschema")
    limits = {"offset_mm": {"max_abs": 3.0, "unit": "mm", **GUARD_U}, "spread_mm": {"max": 1.0, "unit": "mm"}}
    proc = procedure(tmp_path, limits, [fixed_value(u=0.45)])  # U = 0.9: accept |x| ≤ 2.1
    good, bad = run(tmp_path, registry, proc, 2.0, "good.mcap"), run(tmp_path, registry, proc, 2.2, "bad.mcap")
    assert (offset(good)["outcome"], offset(bad)["outcome"]) == ("pass", "fail")
    assert offset(bad)["uncertainty"] == {"u": 0.45, "k": 2.0, "U": 0.9}
    assert offset(bad)["limit"]["guard_band"] == "U" and offset(bad)["limit"]["acceptance"] is None
    assert offset(bad)["message"] == "offset_mm = 2.2 mm (U = 0.90 (k = 2)), outside -3 ≤ x ≤ 3 mm, guard band U = 0.90: accept -2.1 ≤ x ≤ 2.1"
    spread = [m for m in bad["measurements"] if m["name"] == "spread_mm"][0]
    assert spread["uncertainty"] is None
    recorded = [m for m in RunLogReader(tmp_path / "bad.mcap").iter_topic("/verdict/measurement") if m["name"] == "offset_mm"]
    assert recorded[0]["uncertainty"]["U"] == 0.9
    lines = table(bad).splitlines()
    (row,) = [s for s in lines if s.startswith("offset_mm ")]
    assert " 2.2, U = 0.90 (k = 2) " in row and row.endswith("FAIL")
    (row,) = [s for s in lines if s.startswith("spread_mm ")]
    assert "U unknown" in row
    # JUnit (valid against junit-10.xsd): U in the failure's message and in the suite's output
    from metrostand.junit import write_junit

    write_junit(tmp_path / "v.xml", bad, "u_test")
    xmlschema.XMLSchema(str(HERE / "junit-10.xsd")).validate(str(tmp_path / "v.xml"))
    suite = ET.parse(tmp_path / "v.xml").getroot().find("testsuite")
    (case,) = [c for c in suite.iter("testcase") if c.get("name") == "offset_mm"]
    assert "U = 0.90 (k = 2)" in case.find("failure").get("message")
    out = suite.find("system-out").text.splitlines()
    assert "offset_mm (steps[2].analysis): value 2.2 mm, U = 0.90 (k = 2), limit" in out[0]
    assert any(s.startswith("spread_mm") and "U unknown" in s for s in out)


def test_a_step_handler_reports_u_through_runner_measure(tmp_path, registry):
    doc = {"name": "u_probe", "limits": {"probe_mm": {"max": 1.0, "unit": "mm", **GUARD_U}},
           "steps": [{"light": {"on": True}}, {"probe": {"value": 0.85, "u": 0.05}}, {"probe": {"value": 0.85}},
                     {"light": {"on": False}}]}
    path = tmp_path / "probe.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    result, _ = run_procedure(path, STAND, registry=registry, out=tmp_path / "p.mcap", seed=1, echo=lambda s: None)
    with_u, without = result.verdict["measurements"]
    assert with_u["uncertainty"] == {"u": 0.05, "k": 2.0, "U": 0.1} and with_u["outcome"] == "pass"  # 0.85 ≤ 1 − 0.1
    assert without["uncertainty"] is None and without["outcome"] == "error" and "U unknown" in without["message"]


def test_guard_band_u_on_a_measurement_without_uncertainty_is_refused_at_its_line(tmp_path, registry):
    path = procedure(tmp_path, {"spread_mm": {"max": 1.0, "unit": "mm", **GUARD_U}})
    line = next(i for i, s in enumerate(path.read_text().splitlines(), 1) if "guard_band: U" in s)
    with pytest.raises(ValidationFailed) as info:
        load_procedure(path, registry)
    (issue,) = info.value.lines()
    assert issue.startswith(f"{path}:{line}:") and "guard_band U: spread_mm has no uncertainty" in issue
    assert "give a fixed guard band in 'mm' or decision_rule simple_acceptance" in issue
    assert load_procedure(procedure(tmp_path, {"offset_mm": {"max": 1.0, "unit": "mm", **GUARD_U}}, name="ok.yaml"), registry)
    for bad, says in (({"max": 1.0, "unit": "mm", "guard_band": "U"}, "a guard band needs its decision rule named"),
                      ({"max": 1.0, "unit": "mm", "guard_band": "2U", "decision_rule": "guarded_acceptance"}, "guard_band")):
        with pytest.raises(ValidationFailed) as info:
            load_procedure(procedure(tmp_path, {"offset_mm": bad}, name="bad.yaml"), registry)
        assert any(says in s and f"{tmp_path / 'bad.yaml'}:" in s for s in info.value.lines()), info.value.lines()


def test_validate_refuses_guard_band_u_on_the_star_sensors_spot_error(tmp_path, capsys):
    accept = REPO / "procedures" / "star_sensor_acceptance.yaml"
    text = accept.read_text().replace("datasheet: datasheets/", f"datasheet: {accept.parent}/datasheets/")
    path = tmp_path / "accept.yaml"
    path.write_text(text + "limits:\n  spot_error_px: {max: 0.1, unit: px, guard_band: U, decision_rule: guarded_acceptance}\n")
    assert cli.main(["validate", str(path)]) == 2
    err = capsys.readouterr().err
    line = len(path.read_text().splitlines())
    assert f"{path}:{line}:" in err and "guard_band U: spot_error_px has no uncertainty" in err
