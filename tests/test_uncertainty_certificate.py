"""Calibration certificates (docs/uncertainty.md): the PDF rendered to PNG pages with pypdfium2 and read back, every
section present; the HTML parsed by html5lib's strict (WHATWG) parser; conformity statements under both ILAC-G8
decision rules."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from metrostand import cli
from metrostand.plugins.uncertainty.certificate import SECTIONS, variance_shares

pdfium = pytest.importorskip("pypdfium2", reason="pypdfium2 (test extra) renders the certificate PDF")
html5lib = pytest.importorskip("html5lib", reason="html5lib (test extra) validates the certificate HTML")

REPO = Path(__file__).resolve().parents[1]
RUN = REPO / "tests" / "engine_files" / "runs" / "paper3_small.mcap"
PAPER_STAND = REPO / "procedures" / "stands" / "sim_paper_3fov.yaml"
LAB = """lab:
  name: Example Metrology Lab
  address: 1 Test Road, Testville
  accreditation: "ISO/IEC 17025, accreditation no. T-0000 (example)"
  certificate_prefix: EML-
signatory: {name: A. Person, function: head of laboratory}
procedure: {id: MP-MFOV-01, title: Multi-FOV star sensor calibration on a three-axis turntable, version: "1.0"}
"""


@pytest.fixture(scope="module")
def budget(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("cert")
    out = d / "budget.json"
    assert cli.main(["budget", str(RUN), "--stand", str(PAPER_STAND), "--json", str(out)]) == 0
    return out


def customer(tmp: Path, rule: str, f1: float, U: float) -> Path:
    """Tolerances on f[1]: one the value meets with margin, and one it meets by less than U (within the guard band)."""
    p = tmp / f"customer_{rule}.yaml"
    p.write_text(f"""customer: {{name: Star Sensors Inc., address: 2 Orbit Lane, order: PO-77}}
decision_rule: {rule}
tolerances:
  "f[1]": {{lower: {f1 - 10 * U!r}, upper: {f1 + 10 * U!r}}}
  "x0[1]": {{lower: 0, upper: 2048}}
  "f[2]": {{upper: {{placeholder}}}}
""")
    return p


def test_budget_figure_shares_are_of_the_combined_variance(budget):
    """Figure 1's shares: of u_c² (they sum to 1), an input already in Type A (per-point resolution, divergence) none."""
    doc = json.loads(budget.read_text())
    shares = variance_shares(doc)
    np.testing.assert_allclose(shares.sum(axis=1), 1.0, rtol=1e-12)
    in_a = [j for j, c in enumerate(doc["measurands"][0]["type_b"], start=1) if c["in_type_a"]]
    assert in_a and not shares[:, in_a].any()


def test_certificate_pdf_and_html(budget, tmp_path):
    doc = json.loads(budget.read_text())
    assert doc["data"]["kind"] == "run_log" and doc["data"]["devices"]["sensor"]["serial"] == "SIM-MFOV-1"
    m = {x["key"]: x for x in doc["measurands"]}
    f2, U2 = m["f[2]"]["value"], m["f[2]"]["expanded_uncertainty"]
    cust = customer(tmp_path, "guarded_acceptance", m["f[1]"]["value"], m["f[1]"]["expanded_uncertainty"])
    cust.write_text(cust.read_text().replace("{placeholder}", repr(f2 + 0.5 * U2)))  # within the limit, not by U
    lab = tmp_path / "lab.yaml"
    lab.write_text(LAB)
    out = tmp_path / "cert"
    assert cli.main(["certificate", str(budget), "--lab", str(lab), "--customer", str(cust), "--out", str(out),
                     "--accept-untraceable"]) == 0
    # PDF: render every page to PNG, read the text back
    pdf = pdfium.PdfDocument(str(out / "certificate.pdf"))
    assert len(pdf) >= 3
    # the run log's SHA-256 in the document information, where the archive reads it (no text extraction)
    assert pdf.get_metadata_dict()["Keywords"] == f"metrostand-run-sha256:{doc['data']['sha256']}"
    text = ""
    for i, page in enumerate(pdf):
        img = page.render(scale=1.0).to_pil()
        img.save(tmp_path / f"page{i + 1}.png")
        a = np.asarray(img.convert("L"), float)
        assert a.shape[0] > 800 and a.std() > 5  # an A4 page with something on it
        text += page.get_textpage().get_text_range() + "\n"
    flat = " ".join(text.split())
    for i, title in enumerate(SECTIONS, 1):
        assert f"{i}. {title}" in flat, title
    for needle in ("SIM-MFOV-1", doc["data"]["sha256"], "Example Metrology Lab", "Star Sensors Inc.", "MP-MFOV-01",
                   "turntable.inner.accuracy", "ILAC-G8", "f[1]", "2->1.yaw", "Not every toleranced quantity conforms"):
        assert needle in flat, needle
    assert (tmp_path / "page1.png").stat().st_size > 10_000
    # HTML: strict WHATWG parsing raises on any parse error; the sections and both plots are there
    html = (out / "certificate.html").read_text(encoding="utf-8")
    tree = html5lib.HTMLParser(strict=True, namespaceHTMLElements=False).parse(html)
    heads = ["".join(h.itertext()) for h in tree.iter("h2")]
    assert heads == [f"{i}. {t}" for i, t in enumerate(SECTIONS, 1)]
    imgs = [im.get("src") for im in tree.iter("img")]
    assert len(imgs) == 2 and all(s.startswith("data:image/png;base64,") for s in imgs)
    conformity = [sec for sec in tree.iter("section") if "Statement of conformity" in "".join(sec.find("h2").itertext())][0]
    verdicts = {tr[0].text: tr[-1].text for tr in conformity.iter("tr") if tr[0].tag == "td"}
    assert verdicts == {"f[1]": "pass", "x0[1]": "pass", "f[2]": "fail"}  # f[2] is inside its limit by less than U


def test_simple_acceptance_passes_what_the_guard_band_fails():
    """The certificate's conformity through metrostand.limits' rules, with the guard band w = U of each result."""
    from metrostand.plugins.uncertainty.certificate import conformity

    budget = {"measurands": [{"key": "f[1]", "unit": "mm", "value": 10.0, "expanded_uncertainty": 1.0}]}
    tol = {"tolerances": {"f[1]": {"lower": 9.0, "upper": 10.5}}}
    simple = conformity(budget, {**tol, "decision_rule": "simple_acceptance"})
    guarded = conformity(budget, {**tol, "decision_rule": "guarded_acceptance"})
    assert simple["items"][0]["verdict"] == "pass" and simple["all_pass"]
    g = guarded["items"][0]
    assert g["verdict"] == "fail" and g["acceptance"] == [pytest.approx(10.0), pytest.approx(9.5)] and not guarded["all_pass"]
    assert "ILAC-G8" in guarded["rule_text"] and "w = U" in guarded["rule_text"]
    assert conformity(budget, {"tolerances": {}}) is None


def test_html_validator_rejects_broken_html():
    """The strict parser used above does fail on a parse error (the check has teeth)."""
    with pytest.raises(Exception):
        html5lib.HTMLParser(strict=True).parse("<!DOCTYPE html><html><head><title>x</title></head><body><p>a</b></body></html>")
