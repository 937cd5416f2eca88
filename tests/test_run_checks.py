"""What a run says besides its verdict (QA findings 4, 8, 12): ``run`` prints its calibration's own checks at the end
(the SUSPECT line ``calibrate`` prints, exit 3), a fitted focal length far from its nominal is suspect with its likely
cause (a pixel pitch in µm typed as mm), ``validate`` says so from the stand alone, and off a terminal ``run`` prints
progress lines on stderr."""
from __future__ import annotations

import json
import re
from pathlib import Path

from metrostand import cli

REPO = Path(__file__).resolve().parents[1]
PROC = REPO / "procedures" / "multi_fov_calibration.yaml"
STANDS = REPO / "procedures" / "stands"
SMALL = ["--set", "half_width_deg=2.0", "--set", "step_deg=1.0", "--set", "frames=3", "--set", "settle_s=0", "--seed", "5"]


def _run(capsys, stand: Path, out: Path, *extra: str) -> tuple[int, str, str]:
    code = cli.main(["run", str(PROC), "--stand", str(stand), *SMALL, "--out", str(out), *extra])
    o, e = capsys.readouterr()
    return code, o, e


def test_run_prints_its_calibrations_checks_and_exits_3_when_they_fail(tmp_path, capsys):
    code, out, _ = _run(capsys, STANDS / "sim_paper_3fov.yaml", tmp_path / "clean.mcap", "--no-progress")
    lines = out.splitlines()
    assert code == 0, out
    assert re.match(r"multifov_calibration: checks passed: χ²/dof \S+ inside its 99.9 % band", lines[-2]), lines[-2:]
    assert json.loads((tmp_path / "clean" / "calibration.json").read_text())["checks"]["ok"] is True
    # a hidden pixel-phase error (an S-curve its model does not know): calibrate's SUSPECT line, exit 3
    phase = tmp_path / "phase.yaml"
    phase.write_text((STANDS / "sim_paper_3fov.yaml").read_text().replace(
        "      serial: SIM-MFOV-1 ", "      effects: [{id: centroid_pixel_phase, amp_u: 0.05, amp_v: 0.05}]\n      serial: SIM-MFOV-1 "))
    log = tmp_path / "phase.mcap"
    code, out, _ = _run(capsys, phase, log, "--no-progress")
    lines = out.splitlines()
    assert code == 3, out
    assert lines[-2].startswith("metrostand run: SUSPECT RESULT: χ²/dof ") and f"`metrostand diagnose {log} --json" in lines[-2]
    assert cli.main(["calibrate", str(log), "--json", str(tmp_path / "again.json")]) == 3
    again = capsys.readouterr().out.splitlines()[0]
    assert again.split(": ", 1)[1].split(" — ")[0] == lines[-2].split(": ", 1)[1].split(" — ")[0]  # the same findings


def test_a_pixel_pitch_in_micrometres_is_suspect_at_validate_and_at_calibrate(tmp_path, capsys):
    text = (STANDS / "sim_paper_3fov.yaml").read_text()
    stand = tmp_path / "pitch.yaml"
    stand.write_text(text.replace("      pixel_pitch_mm: 0.0055\n", "      pixel_pitch_mm: 5.5\n", 1))
    line = next(i for i, t in enumerate(stand.read_text().splitlines(), 1) if "pixel_pitch_mm: 5.5" in t)
    assert cli.main(["validate", str(stand)]) == 3
    out, err = capsys.readouterr()
    assert out.startswith(f"{stand}: SUSPECT, stand ")
    assert err.splitlines() == [f"metrostand validate: {stand}:{line}:23: nominal.multifov.sensor.pixel_pitch_mm: SUSPECT: pixel "
                                "pitch 5.5 mm is outside the 0.5–50 µm of detectors: in µm instead of mm? (5.5 µm = 0.0055 mm) — "
                                "check the value and its unit"]
    assert cli.main(["validate", str(STANDS / "sim_paper_3fov.yaml")]) == 0
    capsys.readouterr()
    code, out, _ = _run(capsys, stand, tmp_path / "pitch.mcap", "--no-progress")
    assert code == 3, out
    suspect = [t for t in out.splitlines() if t.startswith("metrostand run: SUSPECT RESULT:")]
    assert len(suspect) == 1 and re.search(r"fitted focal length far from its nominal \(f\[1\] \d+ × nominal", suspect[0]), suspect
    assert "the stand's pixel_pitch_mm in µm instead of mm?" in suspect[0]
    checks = json.loads((tmp_path / "pitch" / "calibration.json").read_text())["checks"]
    print("fitted f / nominal f:", checks["optics"]["ratios"])
    assert checks["optics"]["ok"] is False and all(900 < r < 1100 for r in checks["optics"]["ratios"].values())


def test_run_off_a_terminal_prints_progress_lines(tmp_path, capsys, monkeypatch):
    import metrostand.progress

    monkeypatch.setattr(metrostand.progress, "FIRST_S", 0.0)  # lines from the start (a run shorter than 5 s has none)
    code, out, err = _run(capsys, STANDS / "sim_paper_3fov.yaml", tmp_path / "p.mcap")
    assert code == 0, err
    lines = err.splitlines()
    assert lines and all(re.fullmatch(r"metrostand run: \d+ s: points \d+/75 \(\d+ %\)", t) for t in lines), lines
    done = [int(t.split("points ")[1].split("/")[0]) for t in lines]
    assert {10 * d // 75 for d in done} == set(range(1, 11)) and done[-1] == 75, lines  # a line at each tenth
    assert len(lines) < 75  # not one a point
    _, _, quiet = _run(capsys, STANDS / "sim_paper_3fov.yaml", tmp_path / "q.mcap", "--no-progress")
    assert quiet == ""
