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


def test_history_keeps_the_stands_quantities_apart_and_names_a_change_of_stand(tmp_path, capsys):
    """QA finding 7: the same unit calibrated on two stands whose star simulators point differently: α, β change by
    hundreds of σ; that is the stand's, not the sensor's (no FLAG, exit 0), and history says the stands differ."""
    other = tmp_path / "qa_stand.yaml"
    other.write_text(STAND.read_text().replace("name: sim_paper_3fov", "name: qa_stand").replace("alpha_deg: 73.2", "alpha_deg: 100.0")
                     .replace("beta_deg: 89.7", "beta_deg: 89.5"))
    db = tmp_path / "a.sqlite"
    small = ["--set", "half_width_deg=4.0", "--set", "step_deg=2.0", "--set", "frames=5", "--set", "settle_s=0"]
    for i, stand in enumerate((STAND, other)):
        log = tmp_path / f"cal{i + 1}.mcap"
        assert cli.main(["run", str(REPO / "procedures" / "multi_fov_calibration.yaml"), "--stand", str(stand), *small,
                         "--seed", "1", "--out", str(log)]) in (0, 3)  # the same noise: the stand alone differs
        assert cli.main(["archive", "add", str(log), "--db", str(db)]) == 0
    capsys.readouterr()
    code = cli.main(["history", "SIM-MFOV-1", "--db", str(db)])
    out = capsys.readouterr().out
    lines = out.splitlines()
    assert code == 0, out
    assert "NOTE calibration #2 is from stand qa_stand, #1 from stand sim_paper_3fov: the changes between them include" in out
    moved = {line.split()[1].rstrip(":"): float(line.split(" = ")[1].split()[0]) for line in lines if line.startswith("STAND ")}
    print("stand quantities moved (z):", moved)
    assert set(moved) == {"alpha", "beta"} and min(abs(z) for z in moved.values()) > 10, moved
    assert not [line for line in lines if line.startswith("FLAG alpha") or line.startswith("FLAG beta")]
    assert "alpha, beta: the stand's quantities, not the sensor's" in out
    sensor_lines = [line.split()[0] for line in lines if line.startswith("  ")]
    assert sensor_lines[-2:] == ["alpha", "beta"] and "f[1]" in sensor_lines  # the sensor's quantities first
