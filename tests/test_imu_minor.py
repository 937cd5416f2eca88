"""Minor IMU findings (QA 16): import does not overwrite a data set, the Monte Carlo shows its progress, a run's
summary counts the static samples it names, and the dry-run table prints angles without float noise."""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from metrostand import cli
from metrostand.plugins.imu.calibrate import fit_dataset, to_json
from metrostand.plugins.imu.runlog import summarize
from metrostand.plugins.imu.simulate import design, simulate, true_parameters

from shared_data import shared_data

REPO = Path(__file__).resolve().parents[1]
IMU = shared_data() / "imu"
SESSION, SECTIONS = IMU / "example_ferraris_session.csv", IMU / "example_ferraris_session_list.json"


@pytest.mark.skipif(not SESSION.is_file(), reason=f"the real IMU session is not in {IMU}")
def test_import_never_overwrites_a_data_set(tmp_path, capsys):
    argv = ["imu", "import", str(SESSION), "--sections", str(SECTIONS), "--sample-rate-hz", "102.4", "--out", str(tmp_path / "ds")]
    assert cli.main(argv) == 0
    before = (tmp_path / "ds" / "samples.csv").read_bytes()
    capsys.readouterr()
    assert cli.main(argv[:-3] + ["1024", "--out", str(tmp_path / "ds")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "holds a data set already" in err[0] and "give another --out" in err[0]
    assert (tmp_path / "ds" / "samples.csv").read_bytes() == before


def test_montecarlo_reports_progress_on_stderr(capsys):
    assert cli.main(["imu", "montecarlo", "--trials", "2", "--workers", "1"]) == 0
    captured = capsys.readouterr()
    assert re.search(r"^metrostand imu montecarlo: \d+ s: Monte Carlo of the base fit, descriptor noise \(2\)$", captured.err, re.M)
    assert "| acc.s_x |" in captured.out


def test_summary_counts_the_static_samples():
    ds = simulate(design("faces6_rates", static_s=0.5, rate_s=0.3, rates=(10.0,)), true_parameters(np.random.default_rng(0)),
                  fs=100.0, seed=1)
    doc = to_json(ds, fit_dataset(ds))
    static = int(np.sum((ds.kind == "static") & (ds.role == "cal")))
    assert 0 < static < doc["solver"]["samples"]
    assert f"over {static} static samples" in summarize(doc)[0]


@pytest.mark.parametrize("proc", ["imu_rate", "imu_acceptance"])
def test_dry_run_table_has_no_float_noise(proc, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert cli.main(["run", str(REPO / "procedures" / f"{proc}.yaml"), "--stand", str(REPO / "procedures" / "stands" / "sim_imu.yaml"),
                     "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert not re.search(r"\de-\d", out)
    assert re.search(r"outer 0\.\.[\d.]+; rate outer -\d+ deg/s", out)  # the negative rate ends back at 0
