"""The emulated sensors report a serial through their driver's identify (issue: QA, emulated stands' runs ended
"unit under test unidentified" and needed ``archive add --serial``): the emulator's ``serial`` setting, else its
default, as the simulated sensors report theirs. Real runs on the shipped emulated stands (socket:// and pty links,
a real pymodbus server), their logs registered in a real SQLite archive without ``--serial``."""
from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from metrostand import cli
from metrostand.conformance.runs import run_emulated
from metrostand.plugins.imu_stream.emulator import SERIAL as IMU_SERIAL
from metrostand.plugins.telemetry_sensor.emulator import SERIAL as MFOV_SERIAL
from metrostand.replay import replay
from metrostand.runlog import RunLogReader

STANDS = Path(__file__).resolve().parents[1] / "procedures" / "stands"
MOVE = "name: one_move\nsteps:\n  - move: {outer: 1}\n"
SENSOR = {"emu_serial.yaml": ("sensor", MFOV_SERIAL), "emu_serial_tilted.yaml": ("sensor", MFOV_SERIAL),
          "emu_imu_modbus.yaml": ("imu", IMU_SERIAL)}


def _reported(log: Path, device: str) -> dict:
    return json.loads(RunLogReader(log).metadata["devices"][device])["identity"]


@pytest.mark.parametrize("stand", sorted(SENSOR))
def test_an_emulated_sensor_reports_its_default_serial_and_its_run_files_under_it(stand, tmp_path, capsys):
    device, serial = SENSOR[stand]
    procedure = tmp_path / "move.yaml"
    procedure.write_text(MOVE)
    run = run_emulated(procedure, STANDS / stand, tmp_path / "run.mcap", seed=1)
    assert run.error is None, run.error
    assert _reported(run.path, device)["serial"] == serial
    assert RunLogReader(run.path).verdict()["unit_under_test"]["serial"] == serial
    assert cli.main(["archive", "add", str(run.path), "--db", str(tmp_path / "a.sqlite")]) == 0  # no --serial needed
    assert f"sensor {yaml.safe_load((STANDS / stand).read_text())['devices'][device]['kind']} {serial}" in capsys.readouterr().out
    rep = replay(run.path)  # the replayed driver reports what the recorded one did
    assert rep.ok, rep.divergence


def test_an_emulated_sensor_reports_the_serial_of_its_settings(tmp_path):
    stand = yaml.safe_load((STANDS / "emu_serial.yaml").read_text())
    stand["devices"]["sensor"]["settings"]["emulator"]["serial"] = "TLM-4711"
    (tmp_path / "stand.yaml").write_text(yaml.safe_dump(stand))
    procedure = tmp_path / "move.yaml"
    procedure.write_text(MOVE)
    run = run_emulated(procedure, tmp_path / "stand.yaml", tmp_path / "run.mcap", seed=1)
    assert run.error is None, run.error
    assert _reported(run.path, "sensor")["serial"] == "TLM-4711"


@pytest.mark.parametrize("stand", ["emu_imu_modbus.yaml", "emu_serial.yaml"])
def test_an_emulated_sensor_reports_the_serial_its_stand_gives_the_device(stand, tmp_path, capsys):
    """The device's ``serial`` setting, where the simulated IMU takes its serial from, is what the emulator reports
    (it reported its default whatever the stand said) and what the run and the archive file the unit under."""
    device = SENSOR[stand][0]
    data = yaml.safe_load((STANDS / stand).read_text())
    data["devices"][device]["settings"]["serial"] = "LAB-0042"
    (tmp_path / "stand.yaml").write_text(yaml.safe_dump(data))
    procedure = tmp_path / "move.yaml"
    procedure.write_text(MOVE)
    run = run_emulated(procedure, tmp_path / "stand.yaml", tmp_path / "run.mcap", seed=1)
    assert run.error is None, run.error
    assert run.emulator(device).serial == "LAB-0042"
    assert _reported(run.path, device)["serial"] == "LAB-0042"
    assert RunLogReader(run.path).verdict()["unit_under_test"]["serial"] == "LAB-0042"
    assert cli.main(["archive", "add", str(run.path), "--db", str(tmp_path / "a.sqlite")]) == 0
    assert f"sensor {data['devices'][device]['kind']} LAB-0042" in capsys.readouterr().out


def test_a_stand_naming_two_serials_for_one_emulated_sensor_is_refused(tmp_path, capsys):
    data = yaml.safe_load((STANDS / "emu_imu_modbus.yaml").read_text())
    data["devices"]["imu"]["settings"]["serial"] = "LAB-0042"
    data["devices"]["imu"]["settings"]["emulator"]["serial"] = "LAB-0043"
    (tmp_path / "stand.yaml").write_text(yaml.safe_dump(data))
    (tmp_path / "move.yaml").write_text(MOVE)
    assert cli.main(["run", str(tmp_path / "move.yaml"), "--stand", str(tmp_path / "stand.yaml"), "--out", str(tmp_path / "r.mcap")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["metrostand run: device 'imu': settings serial 'LAB-0042' and emulator.serial 'LAB-0043' name two units — "
                   "give the unit's serial once, as the device's serial setting"], err
    assert not (tmp_path / "r.mcap").exists()
