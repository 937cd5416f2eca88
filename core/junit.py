"""A run's verdict as JUnit XML (``metrostand run --junit FILE``), as CI servers and test dashboards read it.

One ``testsuite`` per run (named for the procedure), one ``testcase`` per measurement (``classname``: the
procedure and the step that measured it) and per measuring-less step (an analysis without measurements), with
``failure`` for FAIL, ``error`` for ERROR and ``skipped`` for SKIPPED (their message states U = k u where known);
the suite's ``properties`` hold the unit under test's serial, the run's verdict and its run log, its
``system-out`` a line per measurement: value, U ("U unknown" where its producer reported none) and limit. Valid against the Jenkins xUnit plugin's
``junit-10.xsd`` (tests/junit-10.xsd).
"""
from __future__ import annotations

import socket
import time
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any, Mapping

from .verdict import measured_text

_ELEMENT = {"fail": "failure", "error": "error", "skipped": "skipped"}


def _case(suite: ET.Element, classname: str, name: str, outcome: str, message: str) -> None:
    case = ET.SubElement(suite, "testcase", name=name, classname=classname)
    if outcome in _ELEMENT:
        child = ET.SubElement(case, _ELEMENT[outcome], message=message)
        if outcome != "skipped":
            child.set("type", outcome)
            child.text = message


def junit_xml(record: Mapping[str, Any], procedure: str, run_log: str | Path | None = None) -> bytes:
    """The JUnit XML document of a ``/verdict/run`` record."""
    cases = [(f"{procedure}.{v['step_path']}", f"{v['name']}", v["outcome"], v["message"]) for v in record["measurements"]]
    measured = {v["step_path"] for v in record["measurements"]}
    cases += [(f"{procedure}.{s['step_path']}", s["name"], s["outcome"], s["message"])
              for s in record["steps"] if s["step_path"] not in measured]
    counts = {o: str(sum(1 for c in cases if c[2] == o)) for o in ("fail", "error", "skipped")}
    root = ET.Element("testsuites", name="metrostand", tests=str(len(cases)), failures=counts["fail"], errors=counts["error"])
    suite = ET.SubElement(root, "testsuite", name=procedure, tests=str(len(cases)), failures=counts["fail"],
                          errors=counts["error"], skipped=counts["skipped"], hostname=socket.gethostname(),
                          timestamp=time.strftime("%Y-%m-%dT%H:%M:%S"))
    props = ET.SubElement(suite, "properties")
    unit = record.get("unit_under_test") or {}
    for name, value in (("serial", unit.get("serial") or ""), ("verdict", record["outcome"]),
                        ("run_log", "" if run_log is None else str(run_log)), ("ended", record.get("ended") or "")):
        ET.SubElement(props, "property", name=name, value=value)
    for case in cases:
        _case(suite, *case)
    if record["measurements"]:
        ET.SubElement(suite, "system-out").text = "\n".join(f"{v['name']} ({v['step_path']}): {measured_text(v)}"
                                                             for v in record["measurements"])
    ET.indent(root)
    return ET.tostring(root, encoding="utf-8", xml_declaration=True)


def write_junit(path: str | Path, record: Mapping[str, Any], procedure: str, run_log: str | Path | None = None) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(junit_xml(record, procedure, run_log))
