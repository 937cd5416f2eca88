"""A procedure parameter that ``follows`` a stand setting (``rate_hz: {follows: sensor.rate_hz}``): the IMU
procedures record ``record_s`` seconds at the stand's IMU rate, and a ``--set`` that contradicts the stand is
refused by validate, the dry run and the run alike (QA finding 8: 300 s asked, 600 s written on a 100 Hz IMU)."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from metrostand import cli

REPO = Path(__file__).resolve().parents[1]
ALLAN = REPO / "procedures" / "imu_allan.yaml"


@pytest.fixture
def stand100(tmp_path):
    text = (REPO / "procedures" / "stands" / "sim_imu.yaml").read_text()
    assert text.count("rate_hz: 200") == 1
    path = tmp_path / "sim_imu_100hz.yaml"
    path.write_text(text.replace("rate_hz: 200", "rate_hz: 100"))
    return path


def test_record_follows_the_stand_rate(stand100, tmp_path, capsys):
    out = tmp_path / "allan.mcap"
    assert cli.main(["run", str(ALLAN), "--stand", str(stand100), "--set", "record_s=2", "--set", "settle_s=0",
                     "--seed", "1", "--out", str(out)]) == 0
    doc = json.loads((tmp_path / "allan" / "allan.json").read_text())
    assert doc["duration_s"] == pytest.approx(2.0, abs=0.011) and doc["samples"] == 200


@pytest.mark.parametrize("command", [["validate"], ["run", "--dry-run"]])
def test_contradicting_rate_is_refused(command, stand100, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    argv = [command[0], str(ALLAN), "--stand", str(stand100), "--set", "rate_hz=200", *command[1:]]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--set rate_hz: 200.0 differs from the stand's devices.imu.settings.rate_hz: 100" in err[0]
    assert cli.main([command[0], str(ALLAN), "--stand", str(stand100), "--set", "rate_hz=100", *command[1:]]) == 0
