"""What a certificate states of its budget (docs/uncertainty.md "Certificates"): a simulated stand or assumed Type B
inputs refused unless --accept-untraceable and then stated prominently, customer tolerances on angles in degrees (or
their own unit), a budget missing a measurand its calibration reports refused, the structure matrices, the star
direction and the section-6 errors beside the results, small numbers in exponent notation."""
from __future__ import annotations

import json
import math
import re
from html import unescape
from pathlib import Path

import pytest

from budget_support import run_cli

from metrostand.plugins.uncertainty.certificate import untraceable, value_and_U

REPO = Path(__file__).resolve().parents[1]
RUN = REPO / "tests" / "engine_files" / "runs" / "paper3_small.mcap"
PAPER_STAND = REPO / "procedures" / "stands" / "sim_paper_3fov.yaml"
LAB = "lab: {name: QA Lab, address: Road 1, accreditation: \"DAkkS D-K-00000\"}\n"


@pytest.fixture(scope="module")
def made(tmp_path_factory) -> Path:
    """A folder with the budget of the paper protocol's small run log on its simulated stand and a lab profile."""
    from metrostand import cli

    d = tmp_path_factory.mktemp("trace")
    assert cli.main(["budget", str(RUN), "--stand", str(PAPER_STAND), "--json", str(d / "budget.json")]) == 0
    (d / "lab.yaml").write_text(LAB)
    return d


def _text(html: str) -> str:
    """The words of a certificate's HTML, its tags and images left out."""
    return " ".join(unescape(re.sub(r"<[^>]+>", " ", re.sub(r"<img[^>]*>", "", html))).split())


def test_a_simulated_untraceable_budget_is_refused_unless_accepted_and_then_said_so(made, tmp_path, capsys):
    budget = json.loads((made / "budget.json").read_text())
    assert budget["stand"]["simulated"] == ["sensor", "star", "turntable"]
    code, out, err = run_cli(capsys, "certificate", made / "budget.json", "--lab", made / "lab.yaml", "--out", tmp_path / "no")
    assert code == 3 and out == "" and len(err.splitlines()) == 1
    assert "simulated stand: not a measurement of a physical unit" in err
    assert "traceability not established: inputs assumed (none of the 11 Type B inputs names a certificate)" in err
    assert "--accept-untraceable" in err and not (tmp_path / "no").exists()
    assert run_cli(capsys, "certificate", made / "budget.json", "--lab", made / "lab.yaml", "--out", tmp_path / "yes",
                   "--accept-untraceable")[0] == 0
    html = (tmp_path / "yes" / "certificate.html").read_text()
    notice = re.search(r'<p class="notice"><strong>(.*?)</strong></p>', html).group(1)
    assert notice.startswith("NOT TRACEABLE: simulated stand: not a measurement of a physical unit")
    text = _text(html)
    results = text[text.index("6. Results"):text.index("7. Measurement uncertainty")]
    assert results.split(" ", 2)[2].startswith("NOT TRACEABLE: simulated stand")  # first in the results
    assert "DAkkS D-K-00000 (does not cover this certificate's results" in text
    assert "Traceability not established: inputs assumed" in text[text.index("8. Traceability"):]


def test_inputs_with_certificates_on_a_physical_stand_are_traceable(made):
    """The statement follows the budget: every input naming its certificate and no simulated device, nothing to say;
    one input without, that one named."""
    budget = json.loads((made / "budget.json").read_text())
    budget["stand"]["simulated"] = []
    for x in budget["inputs"]:
        x["certificate"] = "CAL-1"
    assert untraceable(budget) == []
    budget["inputs"][2]["certificate"] = ""
    assert untraceable(budget) == [f"traceability not established: inputs assumed (1 of 11 Type B inputs name no "
                                   f"certificate: {budget['inputs'][2]['id']})"]


def test_tolerances_on_angles_are_degrees_with_a_unit_column(made, tmp_path, capsys):
    """The finding's example: 2->1.pitch within 51.2..51.4 (degrees, as files give angles) passes; the same limits
    read as radians (what the certificate did) would fail. ``unit: rad`` takes radians."""
    m = {x["key"]: x for x in json.loads((made / "budget.json").read_text())["measurands"]}["2->1.pitch"]
    deg = math.degrees(m["value"])
    assert 51.2 < deg < 51.4 and not 51.2 < m["value"] < 51.4
    cust = tmp_path / "cust.yaml"
    cust.write_text("customer: {name: C}\ntolerances:\n  2->1.pitch: {lower: 51.2, upper: 51.4}\n"
                    f"  2->1.yaw: {{lower: {m['value'] - 1}, upper: {m['value'] - 0.5}, unit: rad}}\n")
    assert run_cli(capsys, "certificate", made / "budget.json", "--lab", made / "lab.yaml", "--customer", cust,
                   "--out", tmp_path / "c", "--accept-untraceable")[0] == 0
    html = (tmp_path / "c" / "certificate.html").read_text()
    conf = unescape(html[html.index("Statement of conformity"):])
    assert "<th>unit</th>" in conf
    rows = {r[0]: r for r in (re.findall(r"<td>(.*?)</td>", tr) for tr in re.findall(r"<tr>(.*?)</tr>", conf, re.S)) if r}
    value, U = value_and_U(deg, math.degrees(m["expanded_uncertainty"]))
    assert rows["2->1.pitch"] == ["2->1.pitch", value, U, "deg", "51.2", "51.4", "pass"]
    assert rows["2->1.yaw"][3] == "rad" and rows["2->1.yaw"][-1] == "fail"


def test_a_tolerance_in_a_unit_of_another_quantity_names_its_line(made, tmp_path, capsys):
    cust = tmp_path / "cust.yaml"
    cust.write_text("customer: {name: C}\ntolerances:\n  2->1.pitch: {lower: 51.2, upper: 51.4, unit: mm}\n")
    code, _, err = run_cli(capsys, "certificate", made / "budget.json", "--lab", made / "lab.yaml", "--customer", cust,
                           "--out", tmp_path / "c", "--accept-untraceable")
    assert code == 2 and err == (f"metrostand certificate: {cust}:3:48: tolerances.2->1.pitch.unit: 'mm' is not a unit of "
                                 "2->1.pitch (in rad) — give the limits in arcsec or deg or mrad or rad or urad\n")


def test_a_budget_missing_a_measurand_of_its_calibration_is_refused(made, tmp_path, capsys):
    budget = json.loads((made / "budget.json").read_text())
    budget["measurands"] = [m for m in budget["measurands"] if m["key"] != "f[2]"]
    cut = tmp_path / "cut.json"
    cut.write_text(json.dumps(budget))
    code, _, err = run_cli(capsys, "certificate", cut, "--lab", made / "lab.yaml", "--out", tmp_path / "c", "--accept-untraceable")
    assert code == 2 and err.startswith(f"metrostand certificate: {cut}: measurands: no f[2] (its calibration reports 27 "
                                        "measurands, the budget has 26)") and len(err.splitlines()) == 1
    assert not (tmp_path / "c").exists()


def test_structure_matrices_star_direction_and_section_6_on_the_certificate(made, tmp_path, capsys):
    budget = json.loads((made / "budget.json").read_text())
    result = budget["analysis"]["result"]
    assert run_cli(capsys, "certificate", made / "budget.json", "--lab", made / "lab.yaml", "--out", tmp_path / "c",
                   "--accept-untraceable")[0] == 0
    text = _text((tmp_path / "c" / "certificate.html").read_text())
    U = max(m["expanded_uncertainty"] for m in budget["measurands"] if m["key"].startswith("2->1."))
    row = [value_and_U(x, U)[0] for x in result["structure"]["2->1"]["matrix"][0]]
    assert "Structure matrices M_{S_k}^{S_1}" in text and f"2->1 {' '.join(row)}" in text
    a = result["parameters"]["alpha"]
    assert f"alpha {' '.join(value_and_U(math.degrees(a['value']), math.degrees(a['sigma'])))} deg" in text
    intra = result["metrics"]["intra_fov_rad"]["1"]
    assert f"intra FOV 1 {math.degrees(intra):.3e} deg" in text
    assert "2->1.pitch " + " ".join(value_and_U(math.degrees(budget["measurands"][22]["value"]),
                                                math.degrees(budget["measurands"][22]["expanded_uncertainty"]))) + " deg" in text


@pytest.mark.parametrize("x, U, shown", [
    (-1.32e-5, 4.1e-7, ("-1.320e-05", "4.1e-07")),  # the finding's q1, not 0.00001320
    (2.7e-7, 2.7e-8, ("2.70e-07", "2.7e-08")),
    (-9.96e-7, 9.96e-8, ("-1.00e-06", "1.0e-07")),  # rounding to U's place moves the exponent
    (0.89498, 0.00011, ("0.89498", "0.00011")),  # a value of its own size stays as it is
])
def test_small_numbers_in_exponent_notation(x, U, shown):
    assert value_and_U(x, U) == shown
