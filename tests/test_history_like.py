"""History compares like with like (docs/archive.md): a change's z is in units of the fit σ of both calibrations,
whether a budget gave one of them its u or not; the calibration document and the budget of one data set are one
calibration."""
from __future__ import annotations

import math

import pytest

from budget_support import RATE_TABLE_STAND, run_cli

from metrostand import cli
from metrostand.plugins.archive.db import open_archive
from metrostand.plugins.archive.history import find_sensor, history



def test_a_budgeted_and_an_unbudgeted_calibration_are_compared_by_their_fit_sigma(tmp_path, capsys):
    (tmp_path / "stand.yaml").write_text(RATE_TABLE_STAND)
    db = tmp_path / "a.sqlite"
    for seed in (1, 2):
        ds = tmp_path / f"ds{seed}"
        assert cli.main(["imu", "simulate", str(ds), "--rate-hz", "50", "--static-s", "2", "--rate-s", "2", "--seed", str(seed)]) == 0
        assert run_cli(capsys, "calibrate", ds / "dataset.yaml", "--json", ds / "cal.json")[0] == 0
    assert run_cli(capsys, "budget", tmp_path / "ds2" / "dataset.yaml", "--stand", tmp_path / "stand.yaml",
                 "--json", tmp_path / "ds2" / "budget.json")[0] == 0
    # the second data set's calibration document and its budget: one calibration, u from the budget
    args = [tmp_path / "ds1" / "cal.json", tmp_path / "ds2" / "cal.json", tmp_path / "ds2" / "budget.json"]
    code, out, err = run_cli(capsys, "archive", "add", *args, "--db", db, "--serial", "IMU-9")
    assert code == 0, err
    assert out.splitlines()[-1].startswith(f"{tmp_path / 'ds2' / 'budget.json'}: budget of calibration #2: u from the budget")
    archive = open_archive(str(db))
    with archive.session() as s:
        h = history(s, find_sensor(s, "IMU-9"))
        assert len(h.calibrations) == 2
        e = h.parameters["acc.s_x"]
        assert (e[0].u_source, e[1].u_source) == ("sigma", "budget") and e[1].u > 3 * e[1].sigma  # g's 200 mGal
        assert e[1].z == pytest.approx(e[1].delta / math.hypot(e[0].sigma, e[1].sigma), rel=1e-12)
    archive.close()
    out = run_cli(capsys, "history", "IMU-9", "--db", db)[1]
    assert f"acc.s_x [1]: {e[1].value:.9g} ± {e[1].u:.3g} (u from budget/sigma), change {e[1].z:+.2f} σ" in out
    assert "in units of the fit σ (Type A) of both calibrations" in out
