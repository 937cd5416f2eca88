"""A data set's SHA-256 covers its raw data: the SHA-256 of its manifest (its descriptor and every file it references,
sorted, each with its SHA-256; core/formats.py), in the budget, on the certificate and in the archive, whose
``verify`` finds a changed samples.csv (docs/archive.md, docs/uncertainty.md). A run log's stays the file's."""
from __future__ import annotations

import hashlib
import json
from pathlib import Path

from budget_support import RATE_TABLE_STAND, run_cli

from metrostand import cli

REPO = Path(__file__).resolve().parents[1]


def _nudge(csv: Path) -> None:
    """acc_x of the first sample + 1e-6 m/s² (the data change; the calibration still passes its checks)."""
    lines = csv.read_text().splitlines()
    cells = lines[1].split(",")
    cells[9] = repr(float(cells[9]) + 1e-6)
    lines[1] = ",".join(cells)
    csv.write_text("\n".join(lines) + "\n")


def test_the_data_set_hash_covers_samples_csv_in_budget_certificate_and_archive(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert cli.main(["imu", "simulate", "ds", "--rate-hz", "50", "--static-s", "2", "--rate-s", "2"]) == 0
    Path("stand.yaml").write_text(RATE_TABLE_STAND)
    assert run_cli(capsys, "budget", "ds/dataset.yaml", "--stand", "stand.yaml", "--json", "b1.json")[0] == 0
    data = json.loads(Path("b1.json").read_text())["data"]
    files = {n: hashlib.sha256(Path("ds", n).read_bytes()).hexdigest() for n in ("dataset.yaml", "samples.csv")}
    assert data["manifest"] == [{"name": n, "sha256": h} for n, h in sorted(files.items())]
    lines = "".join(f"{h}  {n}\n" for n, h in sorted(files.items()))  # what `sha256sum dataset.yaml samples.csv` prints
    assert data["sha256"] == hashlib.sha256(lines.encode()).hexdigest()

    db = tmp_path / "a.sqlite"
    assert run_cli(capsys, "archive", "add", "b1.json", "--db", db, "--serial", "IMU-1")[0] == 0
    assert run_cli(capsys, "archive", "verify", "--db", db)[0] == 0
    _nudge(Path("ds", "samples.csv"))
    assert run_cli(capsys, "budget", "ds/dataset.yaml", "--stand", "stand.yaml", "--json", "b2.json")[0] == 0
    changed = json.loads(Path("b2.json").read_text())["data"]
    assert changed["sha256"] != data["sha256"] and changed["manifest"][0] == data["manifest"][0]  # the descriptor is as it was
    code, out, _ = run_cli(capsys, "archive", "verify", "--db", db)
    assert code == 3 and f"CHANGED data set of calibration #1: {tmp_path / 'ds' / 'dataset.yaml'} (SHA-256 registered {data['sha256']}" in out
    code, _, err = run_cli(capsys, "archive", "add", "b1.json", "--db", tmp_path / "b.sqlite", "--serial", "IMU-1")
    assert code == 2 and "its data set ds/dataset.yaml changed since it was budgeted" in err

    (tmp_path / "lab.yaml").write_text("lab: {name: Lab, address: Road 1}\n")
    assert run_cli(capsys, "certificate", "b2.json", "--lab", "lab.yaml", "--out", "cert", "--accept-untraceable")[0] == 0
    html = Path("cert", "certificate.html").read_text()
    raw = html[html.index("Raw data"):html.index("Statement of conformity")]
    assert changed["sha256"] in raw and changed["manifest"][1]["sha256"] in raw and "samples.csv" in raw


def test_a_run_log_hash_is_the_file_s(tmp_path, capsys):
    run = REPO / "tests" / "engine_files" / "runs" / "paper3_small.mcap"
    assert run_cli(capsys, "budget", run, "--stand", REPO / "procedures" / "stands" / "sim_paper_3fov.yaml",
                 "--json", tmp_path / "b.json")[0] == 0
    data = json.loads((tmp_path / "b.json").read_text())["data"]
    assert data["sha256"] == hashlib.sha256(run.read_bytes()).hexdigest() and "manifest" not in data
