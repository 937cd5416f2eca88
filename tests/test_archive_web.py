"""``metrostand archive serve``: the read-only page on localhost, opened in headless Chromium (Debian's package),
which must show a sensor's history and its certificate link; certificates download as registered, a changed
one is refused, and nothing but GET is answered."""
from __future__ import annotations

import os
import subprocess
import sys
import urllib.error
import urllib.request
from html.parser import HTMLParser
from pathlib import Path

import pytest

from archive_support import CHROMIUM, SERIAL, STAND, calibration_runs, rendered_dom
from metrostand import cli

LAB = """lab: {name: Example Metrology Lab, address: "1 Test Road, Testville"}
signatory: {name: A. Person, function: head of laboratory}
procedure: {id: MP-MFOV-01, title: Multi-FOV star sensor calibration on a three-axis turntable, version: "1.0"}
"""


class _Page(HTMLParser):
    """The history tables (rows of cell texts, by parameter; the calibrations table as ``calibrations``), the
    certificate links and the SUSPECT lines of a rendered page."""

    def __init__(self) -> None:
        super().__init__()
        self.tables: dict[str, list[list[str]]] = {}
        self.certificates: list[str] = []
        self.images: list[str] = []
        self.suspect: list[str] = []
        self._table = self._row = None
        self._cell: list[str] | None = None
        self._line: list[str] | None = None

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "table" and (a.get("data-parameter") or a.get("class") == "calibrations"):
            self._table = self.tables.setdefault(a.get("data-parameter") or "calibrations", [])
        elif tag == "p" and a.get("class") == "suspect":
            self._line = []
        elif tag == "tr" and self._table is not None:
            self._row = []
            self._table.append(self._row)
        elif tag in ("td", "th") and self._row is not None:
            self._cell = []
        elif tag == "a" and "certificate" in (a.get("class") or "").split():
            self.certificates.append(a["href"])
        elif tag == "img":
            self.images.append(a.get("src", ""))

    def handle_endtag(self, tag):
        if tag in ("td", "th") and self._cell is not None:
            self._row.append("".join(self._cell).strip())
            self._cell = None
        elif tag == "table":
            self._table = self._row = None
        elif tag == "p" and self._line is not None:
            self.suspect.append("".join(self._line).strip())
            self._line = None

    def handle_data(self, data):
        for text in (self._cell, self._line):
            if text is not None:
                text.append(data)


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    """An archive of three calibrations (FOV 1's f changed at the third), the third run's budget (made with
    --accept-suspect: its calibration is filed as suspect) and certificate, served by ``metrostand archive serve``
    on a free port; yields (base URL, certificate file)."""
    folder = tmp_path_factory.mktemp("web")
    logs = calibration_runs(folder, [9] * 3, change_from=2)
    budget, lab = folder / "budget.json", folder / "lab.yaml"  # the third run's real certificate (docs/uncertainty.md)
    # seed 9's third run has one frame at 5.2σ, beyond the outlier check's 4.8σ (its 0.1 % false alarm): calibrate
    # exits 3 on it, so budget and certificate need --accept-suspect (and say so on the certificate)
    assert cli.main(["budget", str(logs[2]), "--stand", str(STAND), "--json", str(budget), "--accept-suspect"]) == 0
    lab.write_text(LAB)
    assert cli.main(["certificate", str(budget), "--lab", str(lab), "--out", str(folder / "certificate"),
                     "--accept-suspect", "--accept-untraceable"]) == 0
    cert = folder / "certificate" / "certificate.html"
    db = folder / "archive.sqlite"
    assert cli.main(["archive", "add", *map(str, logs), str(cert), str(budget), "--db", str(db)]) == 0  # the budget: suspect
    script = Path(sys.executable).with_name("metrostand")
    proc = subprocess.Popen([str(script), "archive", "serve", "--db", str(db), "--port", "0"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    try:
        line = proc.stdout.readline()
        assert " read-only at http://127.0.0.1:" in line, line + proc.stderr.read()
        yield line.split(" at ")[1].split()[0].rstrip("/"), cert
    finally:
        proc.terminate()
        proc.wait(timeout=30)


def _get(url: str, method: str = "GET") -> tuple[int, bytes]:
    try:
        with urllib.request.urlopen(urllib.request.Request(url, method=method), timeout=60) as r:
            return r.status, r.read()
    except urllib.error.HTTPError as exc:
        return exc.code, exc.read()


@pytest.mark.skipif(not os.path.exists(CHROMIUM), reason=f"no Chromium at {CHROMIUM} (apt-get install chromium)")
def test_the_rendered_page_shows_the_history_and_the_certificate_link(served):
    base, _ = served
    page = _Page()
    dom = rendered_dom(base + "/sensors/1")
    page.feed(dom)
    assert f"star_sensor {SERIAL}</h1>" in dom
    f1 = page.tables["f[1]"]
    assert [row[0] for row in f1] == ["calibration", "#1", "#2", "#3"]
    assert [row[-1] for row in f1[1:]] == ["", "", "FLAG"]
    assert float(f1[3][5]) > 10  # change in units of u
    assert sum(1 for rows in page.tables.values() for row in rows[1:] if row[-1] == "FLAG") == 1
    assert page.certificates == ["/certificates/1"]
    one = _Page()
    one.feed(rendered_dom(base + "/sensors/1/parameters/2-%3E1.yaw"))
    assert list(one.tables) == ["2->1.yaw"] and len(one.tables["2->1.yaw"]) == 4
    assert one.images == ["/sensors/1/plots/2-%3E1.yaw.svg"]


@pytest.mark.skipif(not os.path.exists(CHROMIUM), reason=f"no Chromium at {CHROMIUM} (apt-get install chromium)")
def test_the_page_marks_a_suspect_calibration_as_history_does(served, capsys):
    base, cert = served
    db = cert.parent.parent / "archive.sqlite"
    assert cli.main(["history", SERIAL, "--db", str(db)]) == 3  # the flagged change of f[1]
    printed = [s for s in capsys.readouterr().out.splitlines() if s.startswith("SUSPECT calibration #")]
    # the budget's statement; a run's calibration carries its own checks too (docs/calibration.md), which may flag it
    assert any(s.startswith("SUSPECT calibration #3: ") for s in printed), printed
    dom = rendered_dom(base + "/sensors/1")
    page = _Page()
    page.feed(dom)
    marked = {line.split(":")[0].removeprefix("SUSPECT calibration ") for line in printed}
    assert {row[0] for row in page.tables["calibrations"][1:] if row[0].endswith(" SUSPECT")} == {f"{m} SUSPECT" for m in marked}
    assert page.suspect == printed  # the same statement, word for word


def test_certificates_download_as_registered_and_plots_render(served):
    base, cert = served
    assert _get(base + "/certificates/1") == (200, cert.read_bytes())
    status, svg = _get(base + "/sensors/1/plots/2-%3E1.yaw.svg")
    assert status == 200 and b"<svg" in svg[:400]
    assert _get(base + "/sensors/99")[0] == 404
    status, index = _get(base + "/")
    assert status == 200 and f'<a href="/sensors/1">{SERIAL}</a>'.encode() in index and index.count(b'<a href="/runs/') == 3


def test_the_page_is_read_only(served):
    base, cert = served
    for path in ("/", "/sensors/1", "/certificates/1"):
        assert _get(base + path, "POST")[0] == 405
        assert _get(base + path, "DELETE")[0] == 405


def test_a_changed_certificate_is_not_served(served):
    base, cert = served
    original = cert.read_bytes()
    try:
        cert.write_bytes(original.replace(b"certificate", b"CERTIFICATE"))
        status, body = _get(base + "/certificates/1")
        assert status == 409 and b"changed since it was registered" in body
    finally:
        cert.write_bytes(original)
