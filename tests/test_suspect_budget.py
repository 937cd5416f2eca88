"""A certificate states only what the data support: ``budget`` and ``certificate`` of a result that ``calibrate``
rejects (its SUSPECT exit 3: χ² band, gross outliers; star sensor and IMU alike) or of a run log with points missing
refuse with exit 3 and one line; with ``--accept-suspect`` the budget and the certificate state it and the archive
files the calibration as suspect."""
from __future__ import annotations

import json
import shutil
from pathlib import Path

from budget_support import GRAVITY_INPUT, RATE_TABLE_STAND, run_cli

from metrostand import cli

REPO = Path(__file__).resolve().parents[1]
PAPER_STAND = REPO / "procedures" / "stands" / "sim_paper_3fov.yaml"
IMU_STAND = REPO / "procedures" / "stands" / "sim_imu.yaml"
LAB = "lab: {name: Example Lab, address: 1 Test Road, certificate_prefix: EML-}\n"


def _spoiled_copy(src: Path, dst: Path, csv: str, line: int, col: int, add: float) -> Path:
    """A copy of the data set ``src`` (descriptor) with ``add`` added to column ``col`` of line ``line`` of ``csv``."""
    shutil.copytree(src.parent, dst)
    lines = (dst / csv).read_text().splitlines()
    cells = lines[line - 1].split(",")
    cells[col] = repr(float(cells[col]) + add)
    lines[line - 1] = ",".join(cells)
    (dst / csv).write_text("\n".join(lines) + "\n")
    return dst / src.name


def _refused_then_accepted(capsys, tmp: Path, data: Path, stand: Path, expect: str) -> dict:
    """budget refuses (3, one line naming ``expect`` and the option), --accept-suspect budgets it, the certificate
    refuses its budget in turn and states the finding with the option; returns the budget."""
    budget = tmp / "budget.json"
    code, out, err = run_cli(capsys, "budget", data, "--stand", stand, "--json", budget)
    assert code == 3 and len(err.splitlines()) == 1 and not budget.exists(), err
    assert err.startswith(f"metrostand budget: {data}: SUSPECT: ") and expect in err
    assert err.rstrip().endswith("or give budget --accept-suspect to budget it with that stated")
    code, out, err = run_cli(capsys, "budget", data, "--stand", stand, "--json", budget, "--accept-suspect")
    doc = json.loads(budget.read_text())
    assert code == 0 and expect in doc["suspect"]["statement"] and "SUSPECT" in err
    (tmp / "lab.yaml").write_text(LAB)
    code, _, err = run_cli(capsys, "certificate", budget, "--lab", tmp / "lab.yaml", "--out", tmp / "cert")
    assert code == 3 and len(err.splitlines()) == 1 and expect in err and "certificate --accept-suspect" in err
    assert not (tmp / "cert").exists()
    assert run_cli(capsys, "certificate", budget, "--lab", tmp / "lab.yaml", "--out", tmp / "cert", "--accept-suspect",
                   "--accept-untraceable")[0] == 0
    html = (tmp / "cert" / "certificate.html").read_text()
    head = html[html.index("<h1>"):html.index("<section")]
    assert '<p class="notice"><strong>SUSPECT RESULT: ' in head and expect in head
    return doc


def test_a_star_sensor_calibration_with_an_outlier_is_refused_then_stated_and_archived_suspect(tmp_path, capsys):
    assert cli.main(["simulate", str(tmp_path / "ds"), "--step", "1", "--frames", "5", "--seed", "4"]) == 0
    clean = tmp_path / "ds" / "dataset.yaml"
    assert run_cli(capsys, "budget", clean, "--stand", PAPER_STAND, "--json", tmp_path / "clean.json")[0] == 0
    assert json.loads((tmp_path / "clean.json").read_text())["suspect"] is None
    data = _spoiled_copy(clean, tmp_path / "spoiled", "observations.csv", 601, 7, 500.0)  # FOV 2 point 38 frame 4: u + 500 px
    assert run_cli(capsys, "calibrate", data, "--json", tmp_path / "cal.json")[0] == 3  # what calibrate says of it
    doc = _refused_then_accepted(capsys, tmp_path, data, PAPER_STAND, "FOV 2 point 38 frame 4 (observations.csv line 601)")
    assert doc["suspect"]["points"] is None and doc["suspect"]["failed_checks"][0].startswith("χ²/dof ")
    db = tmp_path / "a.sqlite"
    assert run_cli(capsys, "archive", "add", tmp_path / "budget.json", "--db", db, "--serial", "SN-1")[0] == 0
    code, out, _ = run_cli(capsys, "history", "SN-1", "--db", db)
    assert out.splitlines()[0].endswith(" SUSPECT")
    assert out.splitlines()[1] == f"SUSPECT calibration #1: {doc['suspect']['statement']}"


def test_an_imu_calibration_with_a_spike_is_refused_the_same_way(tmp_path, capsys):
    assert cli.main(["imu", "simulate", str(tmp_path / "ds"), "--rate-hz", "50", "--static-s", "2", "--rate-s", "2"]) == 0
    stand = tmp_path / "stand.yaml"
    stand.write_text(RATE_TABLE_STAND)
    data = _spoiled_copy(tmp_path / "ds" / "dataset.yaml", tmp_path / "spoiled", "samples.csv", 60, 9, 0.5)  # acc_x of p00 + 0.5 m/s²
    assert run_cli(capsys, "calibrate", data, "--json", tmp_path / "cal.json")[0] == 3
    doc = _refused_then_accepted(capsys, tmp_path, data, stand, "beyond χ²")
    assert "1 sample beyond χ²" in doc["suspect"]["failed_checks"][-1]
    # the calibration document that calibrate wrote is archived suspect too
    db = tmp_path / "a.sqlite"
    assert run_cli(capsys, "archive", "add", tmp_path / "cal.json", "--db", db, "--serial", "IMU-1")[0] == 0
    out = run_cli(capsys, "history", "IMU-1", "--db", db)[1]
    assert out.splitlines()[1].startswith("SUSPECT calibration #1: the calibration fails its checks")


def test_an_interrupted_imu_run_is_refused_naming_the_points_missing(tmp_path, capsys):
    run = tmp_path / "imu.mcap"
    assert cli.main(["run", str(REPO / "procedures" / "imu_multiposition.yaml"), "--stand", str(IMU_STAND),
                     "--out", str(run), "--seed", "3", "--no-progress"]) == 0
    stand = tmp_path / "stand.yaml"
    stand.write_text(IMU_STAND.read_text() + GRAVITY_INPUT)
    assert run_cli(capsys, "budget", run, "--stand", stand, "--json", tmp_path / "whole.json")[0] == 0
    cut = tmp_path / "cut.mcap"  # killed late in the run: enough positions to calibrate, the last ones missing
    cut.write_bytes(run.read_bytes()[: int(run.stat().st_size * 0.85)])
    doc = _refused_then_accepted(capsys, tmp_path, cut, stand, " points its run planned: ends after point ")
    p = doc["suspect"]["points"]
    assert p["planned"] is not None and 0 < p["recorded"] < p["planned"]
    assert f"holds {p['recorded']} of {p['planned']} points" in doc["suspect"]["statement"]
