"""Which star sensor a result is of (QA findings 3 and 7): the simulated sensor's serial comes from its stand settings
(else a digest of its hidden truth), a ``multifov-calibration/1`` carries the unit's serial (``calibrate`` its date),
and ``star_sensor_acceptance`` refuses, before anything moves, a calibration of another unit or one that lacks a
parameter its model needs; a calibration written before the sensor block is accepted as before."""
from __future__ import annotations

import json
import re
from pathlib import Path

from metrostand import cli
from metrostand.plugins.multifov.sim_sensor import default_serial

REPO = Path(__file__).resolve().parents[1]
STAND = REPO / "procedures" / "stands" / "sim_paper_3fov.yaml"
ACCEPT = REPO / "procedures" / "star_sensor_acceptance.yaml"
SMALL = ["--set", "half_width_deg=0.5", "--set", "step_deg=0.5", "--set", "frames=2", "--set", "settle_s=0"]


def test_default_serial_differs_with_the_truth():
    tilted = {"effects": [{"id": "detector_tilt", "tau_x": {1: 3e-3}}]}
    assert default_serial({}) != default_serial(tilted) and default_serial(tilted) == default_serial(dict(tilted))
    assert re.fullmatch(r"SIM-MFOV-[0-9A-F]{8}", default_serial({"builtin": "dual"}))


def test_calibrations_carry_the_unit_and_acceptance_refuses_another_units(tmp_path, capsys):
    stand = tmp_path / "lab.yaml"
    stand.write_text(STAND.read_text().replace("serial: SIM-MFOV-1 ", "serial: LAB-0042 "))
    log = tmp_path / "cal.mcap"
    assert cli.main(["run", str(REPO / "procedures" / "multi_fov_calibration.yaml"), "--stand", str(stand), *SMALL,
                     "--seed", "3", "--out", str(log)]) in (0, 3)
    run_cal = json.loads((tmp_path / "cal" / "calibration.json").read_text())
    assert run_cal["sensor"] == {"name": "sim_paper_3fov", "serial": "LAB-0042"} and "date" not in run_cal
    assert cli.main(["calibrate", str(log), "--json", str(tmp_path / "again.json")]) in (0, 3)
    again = json.loads((tmp_path / "again.json").read_text())
    assert again["sensor"]["serial"] == "LAB-0042" and re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ", again["date"])
    capsys.readouterr()
    # LAB-0042's calibration on the shipped stand (SIM-MFOV-1): refused before the run log is written
    out = tmp_path / "acc.mcap"
    assert cli.main(["run", str(ACCEPT), "--stand", str(STAND), "--set", f"calibration={tmp_path / 'again.json'}",
                     "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and not out.exists(), err
    assert "is of unit LAB-0042, the unit under test is SIM-MFOV-1 (identity of device sensor) — nothing moved" in err[0]


def test_a_variant_sensor_without_a_serial_is_refused_against_a_calibration_of_the_shipped_unit(tmp_path, capsys):
    cal = json.loads((ACCEPT.parent / "calibrations" / "sim_paper_3fov.json").read_text())
    assert "sensor" not in cal  # written before the sensor block: accepted as before (tests/test_star_acceptance.py)
    cal["sensor"] = {"name": "sim_paper_3fov", "serial": "SIM-MFOV-1"}
    (tmp_path / "cal.json").write_text(json.dumps(cal))
    variant = tmp_path / "variant.yaml"  # another hidden truth, no serial in its settings
    variant.write_text(STAND.read_text().replace("      serial: SIM-MFOV-1 ", "      # no serial ").replace("f_mm: 64.38", "f_mm: 64.50"))
    out = tmp_path / "acc.mcap"
    assert cli.main(["run", str(ACCEPT), "--stand", str(variant), "--set", f"calibration={tmp_path / 'cal.json'}",
                     "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and not out.exists(), err
    assert re.search(r"is of unit SIM-MFOV-1, the unit under test is SIM-MFOV-[0-9A-F]{8} \(identity of device sensor\)", err[0])
