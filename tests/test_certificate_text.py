"""The certificate's text (docs/uncertainty.md): no "Fit: ? points", figure captions from the sensor's analysis (none
of the star sensor's on an IMU certificate), U to two significant digits with the value rounded to its decimal
place in the results and the conformity tables alike, a number per content, a reversed tolerance refused."""
from __future__ import annotations

import json
import re

import pytest

from budget_support import RATE_TABLE_STAND

from metrostand import cli
from metrostand.plugins.uncertainty.certificate import value_and_U

LAB = "lab: {name: Lab, address: Road 1, certificate_prefix: QAI-}\n"


@pytest.mark.parametrize("x, U, shown", [
    (0.99505, 4.06e-4, ("0.99505", "0.00041")),
    (0.99505123, 4.0e-4, ("0.99505", "0.00040")),  # the second digit kept, a zero too
    (0.099955754, 3.1e-5, ("0.099956", "0.000031")),
    (1.0, 0.0996, ("1.00", "0.10")),  # U rounds up to 0.10: two digits, one decimal place fewer
    (12345.6, 234.0, ("12350", "230")),
])
def test_u_has_two_significant_digits_and_the_value_its_decimal_place(x, U, shown):
    assert value_and_U(x, U) == shown


def _cells(html: str, key: str) -> list[list[str]]:
    """The cells of every table row of ``html`` whose first cell is ``key``."""
    rows = re.findall(r"<tr>(.*?)</tr>", html, re.S)
    return [re.findall(r"<td>(.*?)</td>", r, re.S) for r in rows if r.startswith(f"<td>{key}</td>")]


def test_an_imu_certificate_states_only_what_its_budget_has(tmp_path, capsys):
    assert cli.main(["imu", "simulate", str(tmp_path / "ds"), "--rate-hz", "50", "--static-s", "2", "--rate-s", "2"]) == 0
    (tmp_path / "stand.yaml").write_text(RATE_TABLE_STAND)
    (tmp_path / "lab.yaml").write_text(LAB)
    budget = tmp_path / "b.json"
    assert cli.main(["budget", str(tmp_path / "ds" / "dataset.yaml"), "--stand", str(tmp_path / "stand.yaml"), "--json", str(budget)]) == 0
    m = {x["key"]: x for x in json.loads(budget.read_text())["measurands"]}["acc.s_x"]
    customer = tmp_path / "customer.yaml"
    customer.write_text(f"customer: {{name: C}}\ntolerances:\n  acc.s_x: {{lower: {m['value'] - 0.01!r}, upper: {m['value'] + 0.01!r}}}\n")
    assert cli.main(["certificate", str(budget), "--lab", str(tmp_path / "lab.yaml"), "--out", str(tmp_path / "plain"), "--accept-untraceable"]) == 0
    assert cli.main(["certificate", str(budget), "--lab", str(tmp_path / "lab.yaml"), "--customer", str(customer),
                     "--out", str(tmp_path / "conf"), "--accept-untraceable"]) == 0
    plain, conf = ((tmp_path / d / "certificate.html").read_text() for d in ("plain", "conf"))
    assert "Fit: χ²/dof " in plain and "?" not in plain[plain.index("Fit:"):plain.index("degrees of freedom")]
    assert "image positions" not in plain and "Figure 2" not in plain  # the IMU's analysis has no residual map
    value, U = value_and_U(m["value"], m["expanded_uncertainty"])
    results, conformity = _cells(conf, "acc.s_x")
    assert results[1:3] == [value, U] and conformity[1:3] == [value, U] and len(U.replace(".", "").lstrip("0")) == 2
    numbers = [re.search(r"Certificate number (QAI-\d{8}-[0-9a-f]{8})", h).group(1) for h in (plain, conf)]
    assert numbers[0] != numbers[1]  # two certificates of one budget: with and without the conformity statement
    again = tmp_path / "again"
    assert cli.main(["certificate", str(budget), "--lab", str(tmp_path / "lab.yaml"), "--out", str(again), "--accept-untraceable"]) == 0
    assert f"Certificate number {numbers[0]}" in (again / "certificate.html").read_text()  # the same content, the same number

    reversed_ = tmp_path / "reversed.yaml"
    reversed_.write_text("customer: {name: C}\ntolerances:\n  acc.s_x: {lower: 1.02, upper: 1.0}\n")
    capsys.readouterr()
    code = cli.main(["certificate", str(budget), "--lab", str(tmp_path / "lab.yaml"), "--customer", str(reversed_),
                     "--out", str(tmp_path / "rev")])
    err = capsys.readouterr().err
    assert code == 2 and err == (f"metrostand certificate: {reversed_}:3:13: tolerances.acc.s_x: lower 1.02 is above upper 1 "
                                 "— give the lower limit first (lower ≤ upper)\n")
    assert not (tmp_path / "rev").exists()
