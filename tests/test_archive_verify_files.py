"""``archive verify`` checks every registered file (docs/archive.md): run log, calibration document, budget, certificate.
The finding's example: U multiplied by 10 in the registered budget and the calibration file deleted are reported
(CHANGED, VANISHED; exit status 3), not only the edited certificate."""
from __future__ import annotations

import json
import shutil
from pathlib import Path

from budget_support import run_cli

REPO = Path(__file__).resolve().parents[1]
RUN = REPO / "tests" / "engine_files" / "runs" / "paper3_small.mcap"
PAPER_STAND = REPO / "procedures" / "stands" / "sim_paper_3fov.yaml"


def test_verify_reports_a_changed_budget_and_a_vanished_calibration(tmp_path, capsys):
    log = Path(shutil.copy(RUN, tmp_path / "r.mcap"))
    res = tmp_path / "r"  # the run's results folder: what is in it is the run's
    res.mkdir()
    cal, budget = res / "calibration.json", res / "budget.json"
    assert run_cli(capsys, "calibrate", log, "--json", cal)[0] in (0, 3)
    assert run_cli(capsys, "budget", log, "--stand", PAPER_STAND, "--json", budget)[0] == 0
    (tmp_path / "lab.yaml").write_text("lab: {name: Lab, address: Road 1}\n")
    assert run_cli(capsys, "certificate", budget, "--lab", tmp_path / "lab.yaml", "--out", res / "cert", "--accept-untraceable")[0] == 0
    db = tmp_path / "a.sqlite"
    code, out, err = run_cli(capsys, "archive", "add", log, cal, budget, res / "cert" / "certificate.html", "--db", db)
    assert code == 0, err
    calibration = next(line for line in out.splitlines() if line.startswith(f"{cal.resolve()}: calibration #"))
    n = calibration.split("#")[1].split()[0]
    assert run_cli(capsys, "archive", "verify", "--db", db)[:2] == (0, "4 files checked: 4 unchanged, 0 changed or vanished\n")

    doc = json.loads(budget.read_text())
    for m in doc["measurands"]:
        m["expanded_uncertainty"] *= 10
    budget.write_text(json.dumps(doc, indent=1))
    cal.unlink()
    code, out, _ = run_cli(capsys, "archive", "verify", "--db", db)
    lines = out.splitlines()
    assert code == 3 and lines[-1] == "4 files checked: 2 unchanged, 2 changed or vanished"
    assert f"VANISHED calibration #{n}: {cal.resolve()}" in lines
    changed = [line for line in lines if line.startswith("CHANGED budget of calibration #")]
    assert len(changed) == 1 and f": {budget.resolve()} (SHA-256 registered " in changed[0]

    cal.write_text("{not json")  # a calibration file back under its name, but not the document registered
    code, out, _ = run_cli(capsys, "archive", "verify", "--db", db)
    assert code == 3 and f"CHANGED calibration #{n}: {cal.resolve()} (SHA-256 registered " in out
