"""Which IMU a result is of (QA finding 9): the simulated IMU's serial comes from its stand settings (else a
digest of its hidden truth), ``imu import --serial`` and ``export`` write imu.md §5's ``sensor.serial``, an
``imu-calibration/1`` carries the unit's serial (and ``calibrate`` its date), and ``imu_acceptance`` refuses,
before anything moves, a calibration of another unit."""
from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import yaml

from metrostand import cli
from metrostand.plugins.imu.dataset import write_dataset
from metrostand.plugins.imu.device import default_serial
from metrostand.plugins.imu.simulate import design, simulate, true_parameters

REPO = Path(__file__).resolve().parents[1]
STAND = REPO / "procedures" / "stands" / "sim_imu.yaml"


def test_default_serial_differs_with_the_truth():
    assert default_serial({"truth_seed": 1}) != default_serial({"truth_seed": 2})
    assert default_serial({"truth": {"acc.s_x": 1.001}}) == default_serial({"truth": {"acc.s_x": 1.001}})
    assert re.fullmatch(r"SIM-IMU-[0-9A-F]{8}", default_serial({}))


def test_calibration_carries_the_serial_and_date(tmp_path, capsys):
    ds = simulate(design("faces6_rates", static_s=0.5, rate_s=0.3, rates=(10.0,)), true_parameters(np.random.default_rng(0)),
                  fs=100.0, seed=1)
    ds.sensor["serial"] = "IMU-4711"
    path = write_dataset(ds, tmp_path / "ds")
    assert cli.main(["calibrate", str(path), "--json", str(tmp_path / "cal.json")]) == 0
    doc = json.loads((tmp_path / "cal.json").read_text())
    assert doc["sensor"]["serial"] == "IMU-4711" and re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ", doc["date"])


def test_run_export_and_acceptance_know_the_unit(tmp_path, capsys):
    stand = tmp_path / "stand.yaml"
    stand.write_text(STAND.read_text().replace("serial: SIM-IMU-0001", "serial: LAB-0042"))
    log = tmp_path / "mp.mcap"
    assert cli.main(["run", str(REPO / "procedures" / "imu_multiposition.yaml"), "--stand", str(stand), "--set", "set=faces6",
                     "--set", "record_s=0.1", "--set", "settle_s=0", "--seed", "3", "--out", str(log)]) == 0
    assert json.loads((tmp_path / "mp" / "calibration.json").read_text())["sensor"]["serial"] == "LAB-0042"
    assert cli.main(["export", str(log), str(tmp_path / "exported")]) == 0
    assert yaml.safe_load((tmp_path / "exported" / "dataset.yaml").read_text())["sensor"]["serial"] == "LAB-0042"
    capsys.readouterr()
    # the shipped calibration is of SIM-IMU-0001: refused for LAB-0042, before the run log is written
    out = tmp_path / "acc.mcap"
    cal = REPO / "procedures" / "calibrations" / "sim_imu.json"
    assert cli.main(["run", str(REPO / "procedures" / "imu_acceptance.yaml"), "--stand", str(stand), "--set",
                     f"calibration={cal}", "--seed", "3", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is of unit SIM-IMU-0001, the unit under test is LAB-0042" in err[0] and not out.exists()


def test_import_writes_the_serial(tmp_path):
    from shared_data import shared_data

    imu = shared_data() / "imu"
    session = imu / "example_ferraris_session.csv"
    if not session.is_file():
        import pytest

        pytest.skip(f"the real IMU session is not in {imu}")
    assert cli.main(["imu", "import", str(session), "--sections", str(imu / "example_ferraris_session_list.json"),
                     "--sample-rate-hz", "102.4", "--serial", "FER-01", "--out", str(tmp_path / "ds")]) == 0
    assert yaml.safe_load((tmp_path / "ds" / "dataset.yaml").read_text())["sensor"]["serial"] == "FER-01"
