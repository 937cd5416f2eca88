"""Measurements, limits and verdicts through the real engine: a measurement inside, on and outside its limits,
guard bands (ILAC-G8), an analysis that raises, measuring steps, the run log's records, exit statuses and JUnit XML
validated against the Jenkins junit-10.xsd (tests/junit-10.xsd)."""
from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

import verdict_plugin
from verdict_support import STAND, procedure, run
from metrostand import cli
from metrostand.limits import Limit
from metrostand.registry import Registry
from metrostand.runlog import RunLogReader
from metrostand.session import run_procedure
from metrostand.validation import ValidationFailed
from metrostand.verdict import judge

HERE = Path(__file__).parent
REPO = HERE.parent
ACCEPT = REPO / "procedures" / "star_sensor_acceptance.yaml"
SIM, SIM_TILTED = (REPO / "procedures" / "stands" / f"{n}.yaml" for n in ("sim_paper_3fov", "sim_paper_3fov_tilted"))


@pytest.fixture(scope="module")
def registry() -> Registry:
    return Registry(extra_plugins=[verdict_plugin])


def outcome_of(verdict: dict, name: str) -> str:
    (m,) = [m for m in verdict["measurements"] if m["name"] == name]
    return m["outcome"]


@pytest.mark.parametrize("limit, values", [
    ({"min": -1.0, "max": 1.0}, (0.5, 1.0, 1.5)),
    ({"max_abs": 1.0}, (-0.5, -1.0, -1.25)),
    ({"within": [2.0, 0.5]}, (2.25, 2.5, 2.75)),
    ({"min": 3.0}, (4.0, 3.0, 2.5)),
])
def test_inside_on_and_outside_a_limit_give_pass_pass_fail(tmp_path, registry, limit, values):
    proc = procedure(tmp_path, {"offset_mm": {**limit, "unit": "mm"}})
    got = [run(tmp_path, registry, proc, v, f"r{i}.mcap") for i, v in enumerate(values)]
    assert [outcome_of(v, "offset_mm") for v in got] == ["pass", "pass", "fail"]
    assert [v["outcome"] for v in got] == ["pass", "pass", "fail"]
    assert got[2]["unit_under_test"]["serial"] == "UUT-7"
    assert "offset_mm = " in got[2]["measurements"][0]["message"] and "outside" in got[2]["measurements"][0]["message"]


def test_a_guard_band_turns_a_marginal_pass_into_fail_as_guarded_acceptance_says(tmp_path, registry):
    simple = procedure(tmp_path, {"offset_mm": {"min": 0.0, "max": 1.0, "unit": "mm"}}, name="simple.yaml")
    guarded = procedure(tmp_path, {"offset_mm": {"min": 0.0, "max": 1.0, "unit": "mm", "guard_band": 0.25,
                                                 "decision_rule": "guarded_acceptance"}}, name="guarded.yaml")
    # ILAC-G8 §4.2.2: the acceptance zone is the tolerance zone [0, 1] less w = 0.25 at each end: [0.25, 0.75]
    for value, by_simple, by_guarded in ((0.9, "pass", "fail"), (0.1, "pass", "fail"), (0.75, "pass", "pass"),
                                         (0.25, "pass", "pass"), (0.5, "pass", "pass"), (1.1, "fail", "fail")):
        assert outcome_of(run(tmp_path, registry, simple, value, f"s{value}.mcap"), "offset_mm") == by_simple, value
        v = run(tmp_path, registry, guarded, value, f"g{value}.mcap")
        assert outcome_of(v, "offset_mm") == by_guarded, value
    limit = v["measurements"][0]["limit"]
    assert (limit["decision_rule"], limit["guard_band"], limit["acceptance"]) == ("guarded_acceptance", 0.25, [0.25, 0.75])


def test_a_measurement_with_several_values_passes_only_when_each_does_and_names_the_worst():
    limit = Limit("spread_mm", "mm", None, 1.0)
    v = judge("spread_mm", "mm", {"a": 0.2, "b": 1.5, "c": 1.2}, limit)
    assert (v.outcome, v.worst) == ("fail", "[b]")
    assert judge("spread_mm", "mm", [0.2, 1.0], limit).outcome == "pass"
    assert judge("spread_mm", "mm", {"a": float("nan")}, limit).outcome == "error"
    assert judge("spread_mm", "mm", None, limit).outcome == "skipped"


def test_an_analysis_that_raises_is_an_error_and_the_teardown_still_runs(tmp_path, registry):
    proc = procedure(tmp_path, {"offset_mm": {"max": 1.0, "unit": "mm"}, "broken_mm": {"max": 1.0, "unit": "mm"}},
                     steps=[{"analysis": {"name": "broken"}}, {"analysis": {"name": "fixed_value", "args": {"value": 0.5}}}])
    result, log = run_procedure(proc, STAND, registry=registry, out=tmp_path / "e.mcap", seed=1, echo=lambda s: None)
    v = result.verdict
    assert v["outcome"] == "error"
    assert outcome_of(v, "broken_mm") == "error" and "the analysis fell over" in v["measurements"][0]["message"]
    assert outcome_of(v, "offset_mm") == "pass"  # the steps after it ran
    assert [s["outcome"] for s in v["steps"]] == ["error", "pass"]
    reader = RunLogReader(log)
    events = list(reader.iter_topic("/procedure/events"))
    (err,) = [e for e in events if e["event"] == "analysis_error"]
    assert "RuntimeError: the analysis fell over" in err["error"] and "Traceback" in err["traceback"]
    (down,) = [e for e in events if e["event"] == "teardown"]
    assert {"turntable stopped", "star off"} <= set(down["done"]) and result.teardown.ok
    assert list(reader.iter_topic("/light/star/state"))[-1]["state"]["on"] is False
    assert reader.metadata["verdict"]["outcome"] == "error" and reader.metadata["verdict"]["not_passed"] == "broken_mm"


def test_a_step_type_measures_through_its_handler_and_an_unreported_measurement_is_an_error(tmp_path, registry):
    proc = procedure(tmp_path, {"probe_mm": {"max": 1.0, "unit": "mm"}},
                     steps=[{"probe": {"value": 2.0}}, {"analysis": {"name": "fixed_value", "args": {"value": 0.0, "spread": None}}}])
    v = run(tmp_path, registry, proc, 0.0)
    assert outcome_of(v, "probe_mm") == "fail"
    assert outcome_of(v, "spread_mm") == "skipped"  # reported as not applicable
    assert v["outcome"] == "fail"
    measured = list(RunLogReader(tmp_path / "r.mcap").iter_topic("/verdict/measurement"))
    assert [m["name"] for m in measured] == ["probe_mm", "offset_mm", "spread_mm"]


def test_an_aborted_run_skips_the_measurements_it_did_not_reach(tmp_path, registry):
    from metrostand.runner import RunAborted

    proc = procedure(tmp_path, {"offset_mm": {"max": 1.0, "unit": "mm"}})

    def abort(m):
        if m is not None and m.command == "move":
            raise RunAborted("stop (test)")

    with pytest.raises(RunAborted) as info:
        run_procedure(proc, STAND, registry=registry, out=tmp_path / "a.mcap", sets={"value": 0.0}, seed=1,
                      echo=lambda s: None, on_message=abort)
    v = info.value.verdict
    assert v["outcome"] == "error" and "stop (test)" in v["ended"]
    assert [(m["name"], m["outcome"]) for m in v["measurements"]] == [("offset_mm", "skipped"), ("spread_mm", "skipped")]
    assert RunLogReader(tmp_path / "a.mcap").verdict() == v


# -- limits in procedure files: located errors ---------------------------------------------------------

def _issues(path: Path, registry: Registry) -> list[str]:
    from metrostand.procedure import load_procedure

    with pytest.raises(ValidationFailed) as info:
        load_procedure(path, registry)
    return info.value.lines()


def test_limits_on_unknown_measurements_or_in_another_unit_are_located_errors(tmp_path, registry):
    path = procedure(tmp_path, {"offset_mm": {"max": 1.0, "unit": "um"}, "ofset_mm": {"max": 1.0, "unit": "mm"}})
    text = path.read_text().splitlines()
    unit_line = next(i for i, line in enumerate(text, 1) if "unit: um" in line)
    typo_line = next(i for i, line in enumerate(text, 1) if line.strip().startswith("ofset_mm:"))
    lines = _issues(path, registry)
    assert any(f"{path}:{unit_line}:" in s and "unit mismatch: offset_mm is measured in 'mm', the limit is in 'um'" in s
               for s in lines), lines
    assert any(f"{path}:{typo_line}:" in s and "unknown measurement 'ofset_mm'" in s and "offset_mm" in s for s in lines), lines


@pytest.mark.parametrize("limit, says", [
    ({"max": 1.0, "unit": "mm", "guard_band": 0.1}, "a guard band needs its decision rule named"),
    ({"max": 1.0, "unit": "mm", "decision_rule": "guarded_acceptance"}, "needs a guard_band"),
    ({"min": 0.0, "max": 1.0, "unit": "mm", "guard_band": 0.6, "decision_rule": "guarded_acceptance"}, "leaves no acceptance zone"),
    ({"max": 1.0, "max_abs": 2.0, "unit": "mm"}, "give exactly one of"),
    ({"min": 2.0, "max": 1.0, "unit": "mm"}, "min 2 is above max 1"),
    ({"max": 1.0}, "missing required field 'unit'"),
])
def test_malformed_limits_are_located_errors(tmp_path, registry, limit, says):
    lines = _issues(procedure(tmp_path, {"offset_mm": limit}), registry)
    assert any(says in s and s.startswith(f"{tmp_path / 'p.yaml'}:") for s in lines), lines


def test_a_datasheet_supplies_limits_and_its_own_errors_name_its_lines(tmp_path, registry):
    sheet = tmp_path / "sheet.yaml"
    sheet.write_text("name: test sheet\nlimits:\n  offset_mm: {max: 1.0, unit: mm}\n  spread_mm: {max: 1.0, unit: m}\n")
    path = procedure(tmp_path, {})
    path.write_text(path.read_text().replace("limits: {}", "datasheet: sheet.yaml"))
    lines = _issues(path, registry)
    assert lines == [f"{sheet}:4:31: limits.spread_mm.unit: unit mismatch: spread_mm is measured in 'mm', the limit is in 'm' "
                     "— write the limit in 'mm'"]
    sheet.write_text("name: test sheet\nlimits:\n  offset_mm: {max: 1.0, unit: mm}\n")
    assert outcome_of(run(tmp_path, registry, path, 1.5), "offset_mm") == "fail"
    path.write_text(path.read_text() + "limits:\n  offset_mm: {max: 2.0, unit: mm}\n")  # the procedure's own overrides
    assert outcome_of(run(tmp_path, registry, path, 1.5, "r2.mcap"), "offset_mm") == "pass"


# -- exit statuses and JUnit XML -------------------------------------------------------------------------

def _junit(path: Path) -> ET.Element:
    xmlschema = pytest.importorskip("xmlschema")
    xmlschema.XMLSchema(str(HERE / "junit-10.xsd")).validate(str(path))
    return ET.parse(path).getroot()


def test_exit_status_and_junit_xml_match_the_verdicts(tmp_path, capsys):
    # ERROR: a measurement that cannot be made (one FOV: no FOV pair for inter_fov_error_arcsec); a calibration file the
    # analysis cannot use is refused before anything moves (exit 2, tests/test_cli_bad_input.py)
    cases = {"pass": ([], SIM, 0), "fail": ([], SIM_TILTED, 6), "error": (["--set", "fovs=[1]"], SIM, 7)}
    for outcome, (extra, stand, status) in cases.items():
        xml = tmp_path / f"{outcome}.xml"
        argv = ["run", str(ACCEPT), "--stand", str(stand), "--out", str(tmp_path / f"{outcome}.mcap"), "--seed", "3",
                "--junit", str(xml), "--no-progress", "--set", "step_deg=4.0", *extra]
        assert cli.main(argv) == status, outcome
        printed = capsys.readouterr().out
        verdict = RunLogReader(tmp_path / f"{outcome}.mcap").verdict()
        assert verdict["outcome"] == outcome and f"verdict: {outcome.upper()} (unit under test SIM-MFOV-1" in printed
        root = _junit(xml)
        suite = root.find("testsuite")
        cases_xml = {c.get("name"): c for c in suite.iter("testcase")}
        assert set(cases_xml) == {m["name"] for m in verdict["measurements"]}
        for m in verdict["measurements"]:
            child = {"pass": None, "fail": "failure", "error": "error", "skipped": "skipped"}[m["outcome"]]
            assert [e.tag for e in cases_xml[m["name"]]] == ([child] if child else []), m
            if m["outcome"] != "pass":
                assert cases_xml[m["name"]][0].get("message") == m["message"]
                assert f"FAIL: {m['message']}" in printed or f"ERROR: {m['message']}" in printed
        assert suite.get("failures") == str(sum(m["outcome"] == "fail" for m in verdict["measurements"]))
        assert suite.get("errors") == str(sum(m["outcome"] == "error" for m in verdict["measurements"]))
        props = {p.get("name"): p.get("value") for p in suite.iter("property")}
        assert props["serial"] == "SIM-MFOV-1" and props["verdict"] == outcome


def test_junit_xml_of_every_outcome_is_valid_and_counts_them(tmp_path, registry):
    from metrostand.junit import write_junit

    proc = procedure(tmp_path, {"offset_mm": {"max": 1.0, "unit": "mm"}, "probe_mm": {"max": 1.0, "unit": "mm"}},
                     steps=[{"probe": {"value": 0.5}}, {"analysis": {"name": "fixed_value", "args": {"value": 2.0, "spread": None}}},
                            {"analysis": {"name": "broken"}}])
    v = run(tmp_path, registry, proc, 0.0)
    assert sorted(m["outcome"] for m in v["measurements"]) == ["error", "fail", "pass", "skipped"]
    write_junit(tmp_path / "all.xml", v, "verdict_test", tmp_path / "r.mcap")
    suite = _junit(tmp_path / "all.xml").find("testsuite")
    assert [suite.get(k) for k in ("tests", "failures", "errors", "skipped")] == ["4", "1", "1", "1"]
    kinds = {c.get("name"): [e.tag for e in c] for c in suite.iter("testcase")}
    assert kinds == {"probe_mm": [], "offset_mm": ["failure"], "spread_mm": ["skipped"], "broken_mm": ["error"]}


def test_the_unit_under_test_is_the_named_device_or_the_only_one_neither_stage_nor_light(tmp_path):
    import json

    from metrostand.errors import UserError
    from metrostand.registry import default_registry
    from metrostand.session import unit_under_test
    from metrostand.stand import load_stand

    ident = {"sensor": json.dumps({"identity": {"serial": "SN-1"}}), "star": json.dumps({"identity": {"serial": "STAR-9"}})}
    spec = load_stand(SIM, default_registry())
    assert unit_under_test(spec, ident, None)["serial"] == "SN-1"  # the only device neither stage nor light
    named = tmp_path / "named.yaml"
    named.write_text(SIM.read_text() + "unit_under_test: star\n")
    spec = load_stand(named, default_registry())
    assert unit_under_test(spec, ident, None) == {"serial": "STAR-9", "source": "identity of device star", "device": "star",
                                                  "identity": {"serial": "STAR-9"}}
    assert unit_under_test(spec, ident, "STAR-9")["source"] == "--serial"
    with pytest.raises(UserError, match="--serial SN-2 differs from the serial STAR-9 that device 'star' reports"):
        unit_under_test(spec, ident, "SN-2")
