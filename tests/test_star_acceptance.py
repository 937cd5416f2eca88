"""procedures/star_sensor_acceptance.yaml: passes on the stand with the sensor it was calibrated for, fails naming the
measurements when the sensor carries a detector tilt its calibration does not know; on the simulated stand and
through the emulated SCPI table and telemetry stream; replays reproduce the verdicts; the live view marks failures."""
from __future__ import annotations

from pathlib import Path

import pytest

from metrostand.plugins.telemetry_sensor.emulator import SERIAL as EMU_SERIAL
from metrostand.replay import replay
from metrostand.runlog import RunLogReader
from metrostand.session import run_procedure

REPO = Path(__file__).resolve().parents[1]
ACCEPT = REPO / "procedures" / "star_sensor_acceptance.yaml"
STANDS = REPO / "procedures" / "stands"
FAILING = {"spot_error_px", "intra_fov_error_arcsec", "inter_fov_error_arcsec"}


def accept(tmp_path: Path, stand: str, **kw) -> dict:
    result, log = run_procedure(ACCEPT, STANDS / f"{stand}.yaml", out=tmp_path / f"{stand}.mcap", seed=11, echo=lambda s: None, **kw)
    assert RunLogReader(log).verdict() == result.verdict
    return result.verdict


def failing(verdict: dict) -> set[str]:
    return {m["name"] for m in verdict["measurements"] if m["outcome"] == "fail"}


def test_passes_with_the_calibrated_sensor_and_fails_naming_the_measurements_with_a_hidden_detector_tilt(tmp_path):
    good = accept(tmp_path, "sim_paper_3fov")
    assert good["outcome"] == "pass" and failing(good) == set()
    assert good["unit_under_test"] == {"serial": "SIM-MFOV-1", "source": "identity of device sensor", "device": "sensor",
                                       "identity": {"vendor": "metrostand", "model": "sim-multifov-star-sensor",
                                                    "serial": "SIM-MFOV-1", "firmware": "sim"}}
    bad = accept(tmp_path, "sim_paper_3fov_tilted")
    assert bad["outcome"] == "fail" and failing(bad) == FAILING
    worst = {m["name"]: m for m in bad["measurements"]}["inter_fov_error_arcsec"]
    assert worst["message"].startswith(f"inter_fov_error_arcsec{worst['worst']} = ") and "outside" in worst["message"]
    # the same track on the good sensor stays well inside what the tilted one exceeds
    for name in FAILING:
        g = {m["name"]: m for m in good["measurements"]}[name]
        assert max(g["value"].values()) < g["limit"]["acceptance"][1] / 1.5
    for stand, outcome in (("sim_paper_3fov", "PASS"), ("sim_paper_3fov_tilted", "FAIL")):
        rep = replay(tmp_path / f"{stand}.mcap")
        assert rep.ok and rep.verdict == outcome.lower(), (rep.divergence, rep.analysis_diffs, rep.verdict_diffs)


def test_a_replay_with_other_limits_reports_the_verdict_it_no_longer_reproduces(tmp_path):
    accept(tmp_path, "sim_paper_3fov")
    edited = tmp_path / "edited" / "acceptance.yaml"  # an edited procedure's relative files resolve beside it
    edited.parent.mkdir()
    for folder in ("datasheets", "calibrations"):
        (edited.parent / folder).symlink_to(ACCEPT.parent / folder)
    edited.write_text(ACCEPT.read_text() + "limits:\n  intra_fov_error_arcsec: {max: 0.1, unit: arcsec}\n")
    rep = replay(tmp_path / "sim_paper_3fov.mcap", procedure=edited)
    assert rep.divergence is None and not rep.analysis_diffs
    assert "verdict.outcome: 'pass' recorded, 'fail' replayed" in rep.verdict_diffs
    assert any("intra_fov_error_arcsec" in d and "outcome" in d for d in rep.verdict_diffs)


def test_the_emulated_stand_passes_the_calibrated_sensor_and_fails_the_tilted_one(tmp_path):
    sets = {"step_deg": 4.0, "frames": 5}
    good = accept(tmp_path, "emu_serial", sets=sets)  # the emulated sensor reports its serial (its emulator's default)
    assert good["outcome"] == "pass", [m["message"] for m in good["measurements"]]
    assert good["unit_under_test"]["serial"] == EMU_SERIAL and good["unit_under_test"]["source"] == "identity of device sensor"
    bad = accept(tmp_path, "emu_serial_tilted", sets=sets, serial=EMU_SERIAL)
    assert bad["outcome"] == "fail" and failing(bad) == FAILING
    rep = replay(tmp_path / "emu_serial_tilted.mcap")  # the recorded bytes through the real drivers
    assert rep.ok and rep.verdict == "fail", (rep.divergence, rep.verdict_diffs)
    info = RunLogReader(tmp_path / "emu_serial_tilted.mcap").metadata["verdict"]
    assert (info["outcome"], info["serial"], info["fail"]) == ("fail", EMU_SERIAL, "3")


def test_the_live_view_marks_the_failing_measurements(tmp_path):
    pytest.importorskip("rerun")
    from rerun.chunk import RrdReader

    from metrostand.liveview import LiveView

    live = LiveView("memory")
    accept(tmp_path, "sim_paper_3fov_tilted", sets={"step_deg": 4.0}, live=live)
    live.close()
    rrd = tmp_path / "live.rrd"
    rrd.write_bytes(live.memory.drain_as_bytes())
    logged: dict[str, list[tuple[str, str]]] = {}
    for chunk in RrdReader(str(rrd)).stream():
        if chunk.entity_path.startswith("/verdict/") and not chunk.entity_path.endswith("/value"):
            cols = chunk.to_record_batch().to_pydict()
            if "TextLog:level" in cols:
                for level, text in zip(cols["TextLog:level"], cols["TextLog:text"]):
                    logged.setdefault(chunk.entity_path, []).append((level[0], text[0]))
    assert {f"/verdict/{n}" for n in FAILING} | {"/verdict/run"} <= set(logged)
    for name in FAILING:
        assert logged[f"/verdict/{name}"] == [("ERROR", logged[f"/verdict/{name}"][0][1])]
        assert logged[f"/verdict/{name}"][0][1].startswith(f"FAIL: {name}[")
    assert logged["/verdict/run"][0][0] == "ERROR" and logged["/verdict/run"][0][1].startswith("run FAIL: ")
