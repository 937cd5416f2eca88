"""``budget RUN.mcap --stand S.yaml`` takes the Type B inputs of the stand the run was measured on: a stand of another
name is refused (exit 2, both names); the same stand in another version is taken, and the budget and the certificate
say which inputs differ from the recorded stand file."""
from __future__ import annotations

import json
from pathlib import Path

from budget_support import run_cli

REPO = Path(__file__).resolve().parents[1]
RUN = REPO / "tests" / "engine_files" / "runs" / "paper3_small.mcap"  # recorded on sim_paper_3fov
STAND = REPO / "procedures" / "stands" / "sim_paper_3fov.yaml"


def test_a_stand_of_another_name_is_refused(tmp_path, capsys):
    other = tmp_path / "other.yaml"
    other.write_text(STAND.read_text().replace("name: sim_paper_3fov", "name: other_stand_B", 1))
    code, _, err = run_cli(capsys, "budget", RUN, "--stand", other, "--json", tmp_path / "b.json")
    assert code == 2 and len(err.splitlines()) == 1 and not (tmp_path / "b.json").exists()
    assert err.startswith(f"metrostand budget: {other}:1:1: stand 'other_stand_B' is not the stand the run log recorded "
                          "('sim_paper_3fov') — give the stand file of sim_paper_3fov"), err


def test_a_newer_version_of_the_stand_is_taken_and_its_changed_inputs_stated(tmp_path, capsys):
    run = tmp_path / "run.mcap"  # a small calibration run on the stand as shipped
    assert run_cli(capsys, "run", REPO / "procedures" / "multi_fov_calibration.yaml", "--stand", STAND, "--out", run,
                 "--set", "half_width_deg=4", "--set", "step_deg=2", "--set", "frames=5", "--seed", "3",
                 "--no-progress")[0] == 0
    text = STAND.read_text()
    assert "half_width: 2.0, unit: arcsec" in text  # the collimation's ±2 arcsec (docs/uncertainty.md)
    newer = tmp_path / "sim_paper_3fov.yaml"  # the reference recalibrated: ±1 arcsec
    newer.write_text(text.replace("half_width: 2.0, unit: arcsec", "half_width: 1.0, unit: arcsec", 1))
    assert run_cli(capsys, "budget", run, "--stand", STAND, "--json", tmp_path / "a.json")[0] == 0
    assert run_cli(capsys, "budget", run, "--stand", newer, "--json", tmp_path / "b.json")[0] == 0
    a, b = (json.loads((tmp_path / f).read_text()) for f in ("a.json", "b.json"))
    assert a["stand"]["recorded"] == {"sha256": a["stand"]["sha256"], "identical": True, "changed": [], "added": [],
                                      "removed": []}
    assert b["stand"]["recorded"] == {"sha256": a["stand"]["sha256"], "identical": False,
                                      "changed": ["star_simulator.collimation"], "added": [], "removed": []}
    u = {d["stand"]["path"]: next(x for x in d["inputs"] if x["id"] == "star_simulator.collimation")["standard_uncertainty"]
         for d in (a, b)}
    assert u[str(newer)] * 2 == u[str(STAND)]  # the newer file's input is the one budgeted
    (tmp_path / "lab.yaml").write_text("lab: {name: Lab, address: Road 1}\n")
    for doc, name in ((a, "a.json"), (b, "b.json")):
        assert run_cli(capsys, "certificate", tmp_path / name, "--lab", tmp_path / "lab.yaml", "--out", tmp_path / name[0], "--accept-untraceable")[0] == 0
    said = "The stand file is not the one the run log recorded"
    assert said not in (tmp_path / "a" / "certificate.html").read_text()
    assert (f"{said} (SHA-256 {a['stand']['sha256']}): Type B inputs changed: star_simulator.collimation."
            in (tmp_path / "b" / "certificate.html").read_text())
