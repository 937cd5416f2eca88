"""Every sub-command on bad input: exit status 2 and one line ``metrostand CMD: ...`` on stderr, no traceback.

The cases run in-process through :func:`metrostand.cli.main` (fast); a few run the installed
``metrostand`` entry point in a subprocess. :func:`test_every_command_has_a_case` enumerates the
sub-commands from the parser, so a new command without a bad-input case here fails.
"""
from __future__ import annotations

import argparse
import json
import re
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from imu_sessions import ferraris_session
from metrostand import cli

REPO = Path(__file__).resolve().parents[1]
FILES = REPO / "tests" / "engine_files"
PROC, STAND = FILES / "track_only.yaml", FILES / "stand_sim_nosensor.yaml"
PAPER_PROC, PAPER_STAND = REPO / "procedures" / "multi_fov_calibration.yaml", REPO / "procedures" / "stands" / "sim_paper_3fov.yaml"
IMU_PROC, IMU_STAND = REPO / "procedures" / "imu_multiposition.yaml", REPO / "procedures" / "stands" / "sim_imu.yaml"
ACCEPT = REPO / "procedures" / "star_sensor_acceptance.yaml"
KNOWN_FAULTS = "'no_reply', 'delayed_reply', 'corrupt', 'protocol_error', 'drop_connection', 'stuck_axis', 'interlock'"


@pytest.fixture(scope="module")
def bad(tmp_path_factory) -> Path:
    """A folder of bad inputs (names used by CASES) and one small good data set to spoil."""
    d = tmp_path_factory.mktemp("bad")
    (d / "binary.yaml").write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR" * 20)  # a PNG given as YAML
    (d / "empty.yaml").write_text("")
    (d / "tiny.mcap").write_text("junk!\n")
    (d / "empty.mcap").write_bytes(b"")
    log = (FILES / "runs" / "paper3_small.mcap").read_bytes()
    (d / "cut.mcap").write_bytes(log[: len(log) // 2])  # a run killed half way: no summary, no end
    (d / "headless.mcap").write_bytes(log[:64])  # a run killed before its header was written
    (d / "imu_inputs_stand.yaml").write_text("name: imu_inputs\ndevices:\n  turntable: {kind: turntable, plugin: sim}\n"
                                             "uncertainty:\n  inputs:\n    - {id: g, quantity: gravity, distribution: normal, "
                                             "standard_uncertainty: 200, unit: mGal, source: normal gravity formula}\n")
    (d / "binary.tiff").write_bytes(b"\x00\x01garbage" * 10)
    (d / "junk.json").write_text('{"format": "something else"}')
    (d / "notjson.json").write_text('{"format": "sky-calibration/1",\n "models": oops}\n')  # a JSON cut by hand
    (d / "session.csv").write_text("acc_x,acc_y,acc_z,gyr_x,gyr_y,gyr_z\n" + "0,0,9.81,0,0,0\n" * 20)
    (d / "si").mkdir()
    ferraris_session(d / "si")  # a session in m/s² and deg/s, to be imported as counts
    (d / "sections_list.json").write_text('[[0, 10], [10, 20]]')  # ranges without their section names
    (d / "sections_range.json").write_text('{"x_p": [0, 10]}')
    (d / "emu_fault.yaml").write_text("faults:\n  - {kind: bogus}\n")
    (d / "emu_speed.yaml").write_text("speed: fast\n")
    emu_serial = (REPO / "procedures" / "stands" / "emu_serial.yaml").read_text()
    (d / "emu_fault_stand.yaml").write_text(emu_serial.replace("emulator: {", "emulator: {faults: [{kind: interlok}], ", 1))
    (d / "emu_nan.yaml").write_text("speed: 20\nsettle_s: .nan\n")
    (d / "emu_imu_truth.yaml").write_text("truth: {acc.q: 1}\n")
    emu_imu = (REPO / "procedures" / "stands" / "emu_imu_modbus.yaml").read_text()
    assert "        listen: pty\n" in emu_imu
    (d / "two_serials_stand.yaml").write_text(emu_imu.replace("      rate_hz: 200\n", "      rate_hz: 200\n      serial: LAB-1\n", 1)
                                              .replace("        listen: pty\n", "        listen: pty\n        serial: LAB-2\n", 1))
    (d / "emu_typo.yaml").write_text("speed: 20\nsettle: 0.05\n")  # settle_s misspelt: once served as if not given
    (d / "emu_typo_stand.yaml").write_text(emu_serial.replace("        rate_hz: 1000\n", "        rate_hz: 1000\n        centroid_sigma: 0.1\n", 1))
    text = PAPER_PROC.read_text()
    (d / "typo.yaml").write_text(text.replace("\nsteps:", "\nstesp:"))
    (d / "power.yaml").write_text(text.replace('frames: "${frames}"', 'frames: "${9**9**9}"'))
    (d / "power_param.yaml").write_text(text.replace('frames: "${frames}"', 'frames: "${frames**9**9}"'))
    accept = ACCEPT.read_text().replace("datasheet: datasheets/", f"datasheet: {ACCEPT.parent}/datasheets/")
    (d / "unknown_limit.yaml").write_text(accept + "limits:\n  nosuch_px: {max: 1, unit: px}\n")
    (d / "unit_limit.yaml").write_text(accept + "limits:\n  spot_error_px: {max: 1, unit: mm}\n")
    (d / "uut_stand.yaml").write_text(PAPER_STAND.read_text() + "unit_under_test: camera\n")
    shipped = json.loads((ACCEPT.parent / "calibrations" / "sim_paper_3fov.json").read_text())
    for name, spoil in (("cal_no_f2", lambda c: c["parameters"]["fovs"]["2"].pop("f")), ("cal_no_beta", lambda c: c["parameters"].pop("beta")),
                        ("cal_other_unit", lambda c: c.update(sensor={"name": "other", "serial": "SIM-MFOV-OTHER"}))):
        cal = json.loads(json.dumps(shipped))
        spoil(cal)
        (d / f"{name}.json").write_text(json.dumps(cal))
    (d / "bad_sheet.yaml").write_text("name: bad\nlimits:\n  x_px: {max: 1, unit: px, guard_band: 0.1}\n")
    stand = (REPO / "procedures" / "stands" / "emu_modbus.yaml").read_text()
    dead = stand.replace("      transport: tcp\n", "      transport: tcp\n      host: 127.0.0.1\n      port: 1\n      retries: 0\n", 1)
    dead = dead.replace("      emulator: {speed: 20, settle_s: 0.2}\n", "", 1).replace("      retries: 2\n", "", 1)
    (d / "dead_stand.yaml").write_text(dead)
    imu = IMU_STAND.read_text()
    (d / "imu_bad_effect.yaml").write_text(imu.replace("      rate_hz: 200\n", "      rate_hz: 200\n      effects: [{id: nosuch}]\n", 1))
    (d / "imu_tilt.yaml").write_text(imu.replace("      rate_hz: 200\n", "      rate_hz: 200\n      effects: [{id: segment_orientation}]\n", 1))
    (d / "imu_bad_rate.yaml").write_text(imu.replace("      rate_hz: 200\n", "      rate_hz: -5\n", 1))
    (d / "imu_bad_nominal.yaml").write_text(imu.replace("    mount_deg: [0, 0, 0]\n", "    mount_deg: [0, 0]\n", 1))
    (d / "nan_safety.yaml").write_text(PAPER_STAND.read_text().replace("outer: {min_deg: -60, max_deg: 60,", "outer: {min_deg: -60, max_deg: .nan,", 1))
    (d / "inf_half_width.yaml").write_text(PAPER_STAND.read_text().replace("half_width: 0.7", "half_width: .inf", 1))
    (d / "nan_exposure.yaml").write_text(PAPER_STAND.read_text().replace("exposure_s: 0.1", "exposure_s: .nan", 1))
    (d / "taken").write_text("")  # where a run log taken.mcap would put its result files
    (d / "level7.yaml").write_text(text.replace("level: 1.0}", "level: 7.0}", 1))
    (d / "analysis_typo.yaml").write_text(text.replace("name: multifov_calibration", "name: multifov_calibraton", 1))
    assert 'name: multifov_calibration, json: "${result}"}' in text
    (d / "analysis_loss.yaml").write_text(text.replace('name: multifov_calibration, json: "${result}"}',
                                                       'name: multifov_calibration, json: "${result}", args: {loss: bogus}}', 1))
    (d / "analysis_loss_param.yaml").write_text(text.replace("\nparameters:\n", "\nparameters:\n  loss: {type: str, default: linear}\n", 1)
                                                 .replace('json: "${result}"}', 'json: "${result}", args: {loss: "${loss}"}}', 1))
    (d / "no_capture.yaml").write_text("name: no_capture\nsteps:\n  - move: {outer: 10}\n")
    assert cli.main(["run", str(d / "no_capture.yaml"), "--stand", str(IMU_STAND), "--out", str(d / "imu_empty.mcap"), "--seed", "1"]) == 0
    paper_stand = PAPER_STAND.read_text()
    (d / "badq_stand.yaml").write_text(paper_stand.replace("quantity: turntable_wobble, axis: outer", "quantity: wobbel, axis: outer", 1))
    (d / "noaxis_stand.yaml").write_text(paper_stand.replace("quantity: turntable_wobble, axis: outer", "quantity: turntable_wobble", 1))
    (d / "nohw_stand.yaml").write_text(paper_stand.replace("distribution: normal, standard_uncertainty: 0.1", "distribution: rectangular", 1))
    (d / "budget.json").write_text(json.dumps({
        "format": "metrostand-budget/1", "data": {"path": "x.mcap", "sha256": "0" * 64, "kind": "run_log", "format": "x"},
        "stand": {"path": "s.yaml", "name": "s", "sha256": "0" * 64}, "inputs": [], "coverage_probability": 0.95,
        "measurands": [{"key": "f[1]", "unit": "mm", "value": 1.0, "type_a": {"standard_uncertainty": 0.1, "dof": 10},
                        "type_b": [], "combined_standard_uncertainty": 0.1, "effective_dof": 10, "coverage_factor": 2.2,
                        "expanded_uncertainty": 0.22}], "suspect": None}))
    budget = json.loads((d / "budget.json").read_text())
    budget["data"]["format"], budget["analysis"] = "multifov-dataset/1", {"result": {"parameters": {"fovs": {"1": {}}}}}
    (d / "budget_no_x0.json").write_text(json.dumps(budget))  # its calibration reports x0[1] .. p2[1] too
    (d / "budget_cut.json").write_text('{"format": "metrostand-budget/1", "measurands": []}')
    (d / "lab.yaml").write_text("lab: {name: Lab, address: Road 1}\n")
    from metrostand.plugins.archive.db import open_archive

    open_archive(str(d / "a.sqlite")).close()  # an empty archive (the read commands refuse a missing one)
    (d / "registered.mcap").write_bytes(log)
    (d / "copy.mcap").write_bytes(log)  # a copy of a registered run
    assert cli.main(["archive", "add", str(d / "registered.mcap"), "--db", str(d / "copies.sqlite")]) == 0
    (d / "lab_noaddress.yaml").write_text("lab:\n  name: Lab\n")
    (d / "customer_badkey.yaml").write_text("customer: {name: C}\ntolerances:\n  nosuch: {lower: 1}\n")
    (d / "customer_inf.yaml").write_text("customer: {name: C}\ntolerances:\n  f[1]: {lower: -.inf, upper: 2}\n")
    (d / "customer_unit.yaml").write_text("customer: {name: C}\ntolerances:\n  f[1]: {lower: 1, upper: 2, unit: deg}\n")
    assert cli.main(["simulate", str(d / "ds"), "--frames", "2", "--half-width", "0.5", "--step", "0.25"]) == 0
    assert cli.main(["imu", "simulate", str(d / "imu_ds"), "--design", "single", "--static-s", "2", "--rate-hz", "50"]) == 0
    assert cli.main(["calibrate", str(d / "ds" / "dataset.yaml"), "--json", str(d / "cal.json")]) in (0, 3)
    cal = json.loads((d / "cal.json").read_text())
    del cal["parameters"]["fovs"]["2"]["f"]
    (d / "cal_no_f.json").write_text(json.dumps(cal))
    (d / "imu_cal_cut.json").write_text('{"format": "imu-calibration/1", "parameters": {}}')
    csv = d / "ds" / "observations.csv"
    (d / "ds" / "other_format.yaml").write_text((d / "ds" / "dataset.yaml").read_text().replace("format: multifov-dataset/1",
                                                                                              "format: other-dataset/1"))
    few3 = lambda rows: [r for r in rows if not r.startswith("3,") or r.split(",")[1] in ("0", "1")]  # noqa: E731
    for name, edit in {"nan_cell": lambda rows: rows[:3] + [",".join(rows[3].split(",")[:8] + ["abc", "cal"])] + rows[4:],
                       "nan_u": lambda rows: rows[:4] + [",".join(rows[4].split(",")[:7] + ["nan"] + rows[4].split(",")[8:])] + rows[5:],
                       "few_fov3": few3,
                       "no_column": lambda rows: [rows[0].replace("u_px", "uu_px")] + rows[1:]}.items():
        (d / name).mkdir()
        (d / name / "dataset.yaml").write_text((d / "ds" / "dataset.yaml").read_text())
        (d / name / "observations.csv").write_text("\n".join(edit(csv.read_text().splitlines())) + "\n")
    desc = (d / "ds" / "dataset.yaml").read_text()
    assert "  pixel_pitch_mm: " in desc
    (d / "ds" / "nan_pitch.yaml").write_text(re.sub(r"(?m)^  pixel_pitch_mm: .*$", "  pixel_pitch_mm: .nan", desc))
    return d


# (argv, a piece of the error line); {d}: the bad-input folder, {proc}/{stand}: a small procedure and stand
CASES: list[tuple[list[str], str]] = [
    # run (procedure and stand files, parameter values, expressions, limits, devices)
    (["run", "{d}/nosuch.yaml", "--stand", "{stand}"], "nosuch.yaml: no such file"),
    (["run", "{proc}", "--stand", "{d}/nosuch.yaml"], "nosuch.yaml: no such file"),
    (["run", "{d}/binary.yaml", "--stand", "{stand}"], "binary.yaml:1:1: not a YAML file"),
    (["run", "{d}/empty.yaml", "--stand", "{stand}"], "the file is empty"),
    (["run", "{paper_proc}", "--stand", "{paper_stand}", "--dry-run", "--set", "settle_s=.nan"], "--set settle_s: expected a finite number, got nan"),
    (["run", "{paper_proc}", "--stand", "{paper_stand}", "--dry-run", "--set", "half_width_deg=.inf"], "expected a finite number, got inf"),
    (["run", "{paper_proc}", "--stand", "{paper_stand}", "--dry-run", "--set", "half_width_deg=1e300"], "beyond the expression bounds"),
    (["run", "{paper_proc}", "--stand", "{paper_stand}", "--dry-run", "--set", "step_deg=0.001", "--set", "half_width_deg=50"], "more than 1e+06"),
    (["run", "{d}/power.yaml", "--stand", "{paper_stand}", "--dry-run"], "power.yaml:27:21: steps[1].loop.steps[1].grid.frames: ${9**9**9}: exponent"),
    (["run", "{d}/power_param.yaml", "--stand", "{paper_stand}", "--dry-run"], "${frames**9**9}: exponent"),
    (["run", "{d}/typo.yaml", "--stand", "{paper_stand}", "--dry-run"], "typo.yaml:17:1: stesp: unknown key 'stesp', did you mean 'steps'?"),
    (["run", "{proc}", "--stand", "{stand}", "--set", "nosuch=1"], "--set nosuch: unknown parameter (known: outer_max)"),
    (["run", "{proc}", "--stand", "{stand}", "--set", "outer_max=far"], "--set outer_max: expected float, got str 'far'"),
    (["run", "{proc}", "--stand", "{stand}", "--set", "outer_max"], "expected NAME=VALUE"),
    (["run", "{proc}", "--stand", "{stand}", "--dry-run", "--set", "outer_max=12"],
     "track_only.yaml:6:5: step steps[1].track, point 1: stage 'turntable' axis outer target 12 deg outside the soft limits [-10, 10] deg"),
    (["run", "{paper_proc}", "--stand", "{d}/dead_stand.yaml", "--out", "{d}/dead.mcap"], "dead_stand.yaml: cannot start the stand: turntable:"),
    (["run", "{proc}", "--stand", "{stand}", "--resume", "{d}/nosuch.mcap"], "nosuch.mcap: no such file"),
    (["run", "{proc}", "--stand", "{stand}", "--seed", "x"], "argument --seed: expected an integer >= 0, got 'x'"),
    (["run", "{imu_proc}", "--stand", "{imu_stand}", "--dry-run", "--set", "set=cube"], "imu_multiposition.yaml:15:20: "
     "steps[0].imu_positions: set: expected one of faces6, positions24, got 'cube'"),
    (["run", "{imu_proc}", "--stand", "{d}/imu_bad_effect.yaml", "--dry-run"], "device 'imu': settings: unknown IMU effect 'nosuch'"),
    (["run", "{imu_proc}", "--stand", "{d}/imu_tilt.yaml", "--dry-run"], "effect 'segment_orientation' cannot be hidden in a sensor"),
    (["run", "{d}/unknown_limit.yaml", "--stand", "{paper_stand}", "--dry-run"],
     "limits.nosuch_px: limit on an unknown measurement 'nosuch_px': the procedure's analyses and steps measure inter_fov_error_arcsec"),
    (["run", "{accept}", "--stand", "{paper_stand}", "--serial", "OTHER-1", "--out", "{d}/serial.mcap"],
     "sim_paper_3fov.yaml: --serial OTHER-1 differs from the serial SIM-MFOV-1 that device 'sensor' reports — nothing moved"),
    (["run", "{accept}", "--stand", "{paper_stand}", "--set", "calibration={d}/junk.json", "--out", "{d}/junk_cal.mcap"],
     "junk.json: not a multifov-calibration/1 document — give args.calibration a multifov-calibration/1 file"),
    (["run", "{accept}", "--stand", "{paper_stand}", "--set", "calibration={d}/cal_no_f2.json", "--out", "{d}/no_f2.mcap"],
     "cal_no_f2.json: calibration has no value for f[2] (parameters.fovs.2.f.value) — nothing moved"),
    (["run", "{accept}", "--stand", "{paper_stand}", "--set", "calibration={d}/cal_no_beta.json", "--out", "{d}/no_beta.mcap"],
     "cal_no_beta.json: calibration has no value for beta (parameters.beta.value) — nothing moved"),
    (["run", "{accept}", "--stand", "{paper_stand}", "--set", "calibration={d}/cal_other_unit.json", "--out", "{d}/other.mcap"],
     "is of unit SIM-MFOV-OTHER, the unit under test is SIM-MFOV-1 (identity of device sensor) — nothing moved"),
    (["run", "{proc}", "--stand", "{stand}", "--junit", "{d}"], "bad0: is a folder, expected the file to write — see 'metrostand run --help'"),
    (["run", "{accept}", "--stand", "{paper_stand}", "--junit", "/proc/x.xml"], "argument --junit: /proc/x.xml: cannot create a file in /proc"),
    (["run", "{proc}", "--stand", "{stand}", "--junit", "{d}/ds/dataset.yaml/x.xml"], "ds/dataset.yaml is a file, not a folder"),
    (["run", "{proc}", "--stand", "{stand}", "--out", "{d}/nosuffix"], "nosuffix: a run log needs a suffix"),
    (["run", "{proc}", "--stand", "{stand}", "--out", "{d}"], "is a folder, expected the file to write"),
    (["run", "{proc}", "--stand", "{stand}", "--out", "{d}/tiny.mcap"], "exists already, and a run log is never overwritten"),
    (["run", "{proc}", "--stand", "{stand}", "--out", "{d}/taken.mcap"], "taken: is a file, but the run's result files go into the folder of that name"),
    (["run", "{paper_proc}", "--stand", "{d}/nan_safety.yaml", "--set", "half_width_deg=40", "--set", "step_deg=5", "--out", "{d}/dead.mcap"],
     "nan_safety.yaml:40:36: safety.turntable.outer.max_deg: nan is not a finite number"),
    (["run", "{accept}", "--stand", "{d}/nan_exposure.yaml", "--dry-run"], "nan_exposure.yaml:23:19: devices.sensor.settings.exposure_s: nan is not"),
    (["run", "{d}/level7.yaml", "--stand", "{paper_stand}", "--out", "{d}/dead.mcap"], "level7.yaml:18:30: steps[0].light.level: 7.0 is greater"),
    (["run", "{proc}", "--stand", "{stand}", "--out", "{d}/rerun.mcap", "--rerun", "bogus"],
     "argument --rerun: expected spawn, serve or save:PATH, got 'bogus'"),
    (["run", "{proc}", "--stand", "{stand}", "--out", "{d}/rerun.mcap", "--rerun", "save:"], "expected spawn, serve or save:PATH"),
    # validate
    (["validate", "{d}/nan_safety.yaml"], "nan_safety.yaml:40:36: safety.turntable.outer.max_deg: nan is not a finite number — write a finite"),
    (["validate", "{d}/level7.yaml"], "level7.yaml:18:30: steps[0].light.level: 7.0 is greater than the maximum of 1"),
    (["validate", "{d}/analysis_typo.yaml"], "analysis_typo.yaml:32:22: steps[3].analysis.name: unknown analysis 'multifov_calibraton'"),
    (["validate", "{d}/analysis_loss.yaml"], "analysis_loss.yaml:32:76: steps[3].analysis.args.loss: expected one of 'linear', "
     "'soft_l1', 'huber', 'cauchy', 'arctan', got 'bogus'"),
    (["run", "{d}/analysis_loss.yaml", "--stand", "{paper_stand}", "--out", "{d}/dead.mcap"], "analysis_loss.yaml:32:76: "
     "steps[3].analysis.args.loss: expected one of 'linear', 'soft_l1', 'huber', 'cauchy', 'arctan', got 'bogus'"),
    (["run", "{d}/analysis_loss_param.yaml", "--stand", "{paper_stand}", "--set", "loss=bogus", "--out", "{d}/dead.mcap"],
     "analysis_loss_param.yaml:33:76: steps[3].analysis.args.loss: expected one of 'linear', 'soft_l1', 'huber', 'cauchy', 'arctan'"),
    (["validate", "{d}/imu_bad_rate.yaml"], "imu_bad_rate.yaml:23:16: devices.imu.settings.rate_hz: -5 is less than or equal to the minimum of 0"),
    (["validate", "{d}/imu_bad_nominal.yaml"], "imu_bad_nominal.yaml:63:16: nominal.imu.mount_deg: [0, 0] is too short"),
    (["validate", "{d}/binary.yaml"], "binary.yaml:1:1: not a YAML file (byte 0x89 is not UTF-8 text)"),
    (["validate", "{d}/typo.yaml"], "typo.yaml:17:1: stesp: unknown key 'stesp', did you mean 'steps'?"),
    (["validate", "{d}/power.yaml"], "exponent 3.87e+08 beyond the expression bounds"),
    (["validate", "{d}/nosuch.yaml"], "nosuch.yaml: no such file"),
    (["validate", "{d}/empty.yaml"], "empty.yaml:1:1: neither a stand file"),
    (["validate", "{d}/unit_limit.yaml"], "spot_error_px.unit: unit mismatch: spot_error_px is measured in 'px', the limit is in 'mm'"),
    (["validate", "{d}/uut_stand.yaml"], "unit_under_test: unknown device 'camera' (devices: turntable, star, sensor)"),
    (["validate", "{d}/bad_sheet.yaml"], "bad_sheet.yaml:3:3: limits.x_px: a guard band needs its decision rule named"),
    (["validate", "{proc}", "--stand", "{stand}", "--set", "outer_max=12"], "track_only.yaml:6:5: step steps[1].track, point 1: "
     "stage 'turntable' axis outer target 12 deg outside the soft limits [-10, 10] deg — nothing moved"),
    # run logs
    (["replay", "{d}/nosuch.mcap"], "nosuch.mcap: no such file"),
    (["replay", "{d}/tiny.mcap"], "tiny.mcap: is not an MCAP file"),
    (["replay", "{d}/cut.mcap"], "cut.mcap: ends after point 90 (the run was interrupted?) — `metrostand recover"),
    (["replay", "{d}/empty.mcap"], "empty.mcap: is empty (0 bytes), not an MCAP run log"),
    (["recover", "{d}/tiny.mcap"], "tiny.mcap: is not an MCAP file"),
    (["recover", "{d}/empty.mcap"], "empty.mcap: is empty"),
    (["export", "{d}/empty.mcap", "{d}/out"], "empty.mcap: is empty"),
    (["run", "{proc}", "--stand", "{stand}", "--resume", "{d}/tiny.mcap"], "tiny.mcap: is not an MCAP file"),
    (["recover", "{d}/nosuch.mcap"], "nosuch.mcap: no such file"),
    (["export", "{d}/nosuch.mcap", "{d}/out"], "nosuch.mcap: no such file"),
    (["export", "{d}/tiny.mcap", "{d}/out"], "tiny.mcap: is not an MCAP file"),
    (["export", "{d}/imu_empty.mcap", "{d}/out"], "imu_empty.mcap: no IMU samples (channels acc and gyr of imu) in the run's points"),
    (["calibrate", "{d}/imu_empty.mcap", "--json", "{d}/c.json"], "imu_empty.mcap: no IMU samples"),
    (["diagnose", "{d}/imu_empty.mcap", "--json", "{d}/g.json"], "imu_empty.mcap: no IMU samples"),
    # imu (the IMU plugin's tools)
    (["imu", "import", "{d}/nosuch.csv", "--sample-rate-hz", "100", "--out", "{d}/imu"], "nosuch.csv: no such session file"),
    (["imu", "import", "{d}/session.csv", "--sections", "{d}/notjson.json", "--sample-rate-hz", "100", "--out", "{d}/imu"],
     "notjson.json:2:12: not JSON (Expecting value) — give --sections a JSON object {section: {start, end}, ...}"),
    (["imu", "import", "{d}/session.csv", "--sections", "{d}/sections_list.json", "--sample-rate-hz", "100", "--out", "{d}/imu"],
     "sections_list.json:1:1: not a JSON object of sections — give --sections a JSON object"),
    (["imu", "import", "{d}/session.csv", "--sections", "{d}/sections_range.json", "--sample-rate-hz", "100", "--out", "{d}/imu"],
     "sections_range.json:1:2: x_p: range [0, 10] is not {start, end} in whole sample indices"),
    (["imu", "simulate", "{d}/imu_sim", "--effect", "nosuch:x=1"], "--effect nosuch: not an IMU effect"),
    (["imu", "allan", "{d}/nosuch.yaml", "--json", "{d}/a.json"], "nosuch.yaml: no such data set descriptor"),
    (["imu", "montecarlo", "--trials", "x"], "argument --trials: expected an integer >= 1, got 'x'"),
    (["imu", "import", "{d}/si/session.csv", "--sections", "{d}/si/session_sections.json", "--sample-rate-hz", "100",
      "--units", "counts", "--out", "{d}/imu"], "session.csv: --units counts: the accelerometer scales estimated from the "
     "statics, 1, 1, 1 counts per m/s² (x, y, z), are implausible for counts (fewer than 2 per m/s², docs/imu.md): the "
     "outputs look like m/s² already — import it with --units si"),
    (["imu", "import", "{d}/nosuch.csv", "--sample-rate-hz", "-5", "--out", "{d}/imu"], "argument --sample-rate-hz: expected a finite number > 0, got '-5'"),
    (["imu", "import", "{d}/nosuch.csv", "--sample-rate-hz", "nan", "--out", "{d}/imu"], "argument --sample-rate-hz: expected a finite number > 0, got 'nan'"),
    (["imu", "simulate", "{d}/imu_sim", "--static-s", "inf"], "argument --static-s: expected a finite number > 0, got 'inf'"),
    (["design", "--stand", "{paper_stand}", "--out", "{d}/dz", "--settle", "nan"], "argument --settle: expected a finite number >= 0"),
    (["run", "{proc}", "--stand", "{stand}", "--seed", "-1"], "argument --seed: expected an integer >= 0, got '-1'"),
    (["imu", "simulate", "{d}/imu_sim", "--design", "bogus"], "argument --design: invalid choice: 'bogus' (choose from 'positions24_rates'"),
    (["imu", "allan", "{d}/imu_ds/dataset.yaml", "--json", "{d}/a.json", "--segment", "bogus"],
     "imu_ds/dataset.yaml: --segment bogus: no static segment of that name (static: p00) — give --segment"),
    (["imu", "allan", "{d}/imu_ds/dataset.yaml", "--json", "{d}/a.json", "--calibration", "{d}/junk.json"],
     "junk.json: not a imu-calibration/1 document — give --calibration the imu-calibration/1 JSON"),
    (["imu", "allan", "{d}/imu_ds/dataset.yaml", "--json", "{d}/a.json", "--calibration", "{d}/binary.yaml"], "binary.yaml:1:1: not a JSON file"),
    (["imu", "allan", "{d}/imu_ds/dataset.yaml", "--json", "{d}/a.json", "--calibration", "{d}/imu_cal_cut.json"],
     "imu_cal_cut.json: parameters: no acc.s_x (and 23 more of the base parameters)"),
    # calibrate and diagnose (data sets, effects)
    (["calibrate", "{d}/nosuch.yaml", "--json", "{d}/c.json"], "nosuch.yaml: no such file"),
    (["calibrate", "{d}/ds/nan_pitch.yaml", "--json", "{d}/c.json"], "nan_pitch.yaml:4:19: sensor.pixel_pitch_mm: nan is not a finite number"),
    (["calibrate", "{d}/ds/dataset.yaml", "--json", "{d}/ds/dataset.yaml/x.json"],
     "/ds/dataset.yaml is a file, not a folder — see 'metrostand calibrate --help'"),
    (["calibrate", "{d}/ds/dataset.yaml", "--json", "{d}/c.json", "--report", "{d}/ds/dataset.yaml"], "ds/dataset.yaml: is a file, expected a folder to write into"),
    (["calibrate", "{d}/ds/dataset.yaml", "--json", "{d}/c.json", "--fixed", "bogus"],
     "--fixed bogus: the model has no such parameter (known: star_xi, star_eta, yaw[1],"),
    (["calibrate", "{d}/ds/dataset.yaml", "--json", "{d}/c.json", "--fixed", "f[9]"], "--fixed f[9]: the model has no such parameter"),
    (["calibrate", "{d}/ds/dataset.yaml", "--json", "{d}/c.json", "--loss", "bogus"],
     "argument --loss: invalid choice: 'bogus' (choose from 'linear', 'soft_l1', 'huber', 'cauchy', 'arctan')"),
    # budget (Type B inputs from the stand file)
    (["budget", "{d}/ds/dataset.yaml", "--stand", "{stand}", "--json", "{d}/b.json"], "declares no Type B inputs"),
    (["budget", "{d}/ds/dataset.yaml", "--stand", "{d}/badq_stand.yaml", "--json", "{d}/b.json"], "quantity 'wobbel' is not one"),
    (["budget", "{d}/ds/dataset.yaml", "--stand", "{d}/noaxis_stand.yaml", "--json", "{d}/b.json", "--accept-suspect"],
     "noaxis_stand.yaml:64:7: input turntable.outer.wobble: turntable_wobble needs axis (outer, middle or inner) — add axis"),
    (["budget", "{d}/ds/dataset.yaml", "--stand", "{d}/nohw_stand.yaml", "--json", "{d}/b.json"], "a rectangular distribution needs half_width"),
    (["budget", "{d}/ds/dataset.yaml", "--stand", "{d}/inf_half_width.yaml", "--json", "{d}/b.json"],
     "inf_half_width.yaml:59:47: uncertainty.inputs[0].half_width: inf is not a finite number"),
    (["budget", "{d}/nosuch.yaml", "--stand", "{paper_stand}", "--json", "{d}/b.json"], "nosuch.yaml: no such file"),
    (["budget", "{d}/headless.mcap", "--stand", "{d}/imu_inputs_stand.yaml", "--json", "{d}/b.json"],
     "headless.mcap: ends before its run header was written"),
    (["budget", "{d}/ds/dataset.yaml", "--stand", "{paper_stand}", "--json", "{d}/b.json", "--mc-batch", "0"], "--mc-batch"),
    # certificate (budget document, lab profile, customer file)
    (["certificate", "{d}/nosuch.json", "--lab", "{d}/lab.yaml", "--out", "{d}/cert"], "nosuch.json: no such file"),
    (["certificate", "{d}/junk.json", "--lab", "{d}/lab.yaml", "--out", "{d}/cert"],
     "junk.json: not a metrostand-budget/1 document — give the JSON that metrostand budget wrote"),
    (["certificate", "{d}/notjson.json", "--lab", "{d}/lab.yaml", "--out", "{d}/cert"],
     "notjson.json:2:12: not JSON (Expecting value) — give the JSON that metrostand budget wrote"),
    (["certificate", "{d}/binary.yaml", "--lab", "{d}/lab.yaml", "--out", "{d}/cert"], "binary.yaml"),
    (["certificate", "{d}/budget_cut.json", "--lab", "{d}/lab.yaml", "--out", "{d}/cert"], "budget_cut.json: (top): 'data' is a required property"),
    (["certificate", "{d}/budget.json", "--lab", "{d}/lab_noaddress.yaml", "--out", "{d}/cert"], "lab_noaddress.yaml:2:3: lab: missing required field 'address'"),
    (["certificate", "{d}/budget.json", "--lab", "{d}/lab.yaml", "--customer", "{d}/customer_badkey.yaml", "--out", "{d}/cert"],
     "customer_badkey.yaml:3:3: tolerances for nosuch: not among the budget's measurands (f[1]) — name measurands of the budget"),
    (["certificate", "{d}/budget.json", "--lab", "{d}/lab.yaml", "--customer", "{d}/customer_inf.yaml", "--out", "{d}/cert"],
     "customer_inf.yaml:3:17: tolerances.f[1].lower: -inf is not a finite number — write a finite value (no .nan, .inf)"),
    (["certificate", "{d}/budget.json", "--lab", "{d}/empty.yaml", "--out", "{d}/cert"], "empty.yaml:1:1: (top): the file is empty (expected a YAML mapping)"),
    (["certificate", "{d}/budget_no_x0.json", "--lab", "{d}/lab.yaml", "--out", "{d}/cert"],
     "budget_no_x0.json: measurands: no x0[1], y0[1], q1[1], q2[1], p1[1], p2[1] (its calibration reports 7 measurands"),
    (["certificate", "{d}/budget.json", "--lab", "{d}/lab.yaml", "--customer", "{d}/customer_unit.yaml", "--out", "{d}/cert"],
     "customer_unit.yaml:3:36: tolerances.f[1].unit: 'deg' is not a unit of f[1] (in mm) — give the limits in mm"),
    (["calibrate", "{d}/binary.yaml", "--json", "{d}/c.json"], "not a YAML file"),
    (["calibrate", "{d}/nan_cell/dataset.yaml", "--json", "{d}/c.json"], "observations.csv:4:9: v_px: non-numeric value 'abc' — write "
     "the measured number there, or remove the row of a frame that has none"),
    (["calibrate", "{d}/nan_u/dataset.yaml", "--json", "{d}/c.json"], "observations.csv:5:8: u_px: non-finite value nan — write the "
     "measured number there, or remove the row of a frame that has none"),
    (["calibrate", "{d}/few_fov3/dataset.yaml", "--json", "{d}/c.json"], "few_fov3/dataset.yaml: too few points to determine yaw[3], "
     "pitch[3], roll[3], f[3], x0[3], y0[3] (points per FOV: {1: 20, 2: 20, 3: 2}) — the data set holds 2 calibration points of FOV 3 "
     "(3 needed): add points of that FOV, or hold its parameters with --fixed"),
    (["calibrate", "{d}/ds/other_format.yaml", "--json", "{d}/c.json"], "other_format.yaml:1:1: format: 'other-dataset/1' is no data set "
     "format that calibrate takes (known: imu-dataset/1, multifov-dataset/1) — give a data set of a known format"),
    (["diagnose", "{d}/ds/other_format.yaml", "--json", "{d}/g.json"], "is no data set format that diagnose takes (known: imu-dataset/1, "
     "multifov-dataset/1)"),
    (["imu", "import", "{d}/binary.yaml", "--sample-rate-hz", "100", "--out", "{d}/imu"], "binary.yaml:1:1: not a CSV file (byte 0x89 "
     "is not UTF-8 text) — give the CSV file, not a binary one"),
    (["calibrate", "{d}/ds/dataset.yaml", "--json", "{d}/c.json", "--effect", "nosuch:x=1"], "unknown model extension 'nosuch'"),
    (["calibrate", "{d}/tiny.mcap", "--json", "{d}/c.json"], "tiny.mcap: is not an MCAP file"),
    (["diagnose", "{d}/nosuch.yaml", "--json", "{d}/g.json"], "nosuch.yaml: no such file"),
    (["diagnose", "{d}/binary.yaml", "--json", "{d}/g.json"], "not a YAML file"),
    (["diagnose", "{d}/nan_cell/dataset.yaml", "--json", "{d}/g.json"], "non-numeric value 'abc'"),
    (["diagnose", "{d}/no_column/dataset.yaml", "--json", "{d}/g.json"], "observations.csv:1: u_px: missing column 'u_px'"),
    (["diagnose", "{d}/typo.yaml", "--json", "{d}/g.json"], "typo.yaml:1:1: missing required field 'format'"),
    (["diagnose", "{d}/tiny.mcap", "--json", "{d}/g.json"], "tiny.mcap: is not an MCAP file"),
    (["diagnose", "{d}/empty.mcap", "--json", "{d}/g.json"], "empty.mcap: is empty"),
    (["diagnose", "{d}/ds/dataset.yaml", "--json", "{d}/g.json", "--alpha", "2"], "argument --alpha"),
    # simulate (effects, track options, stand files)
    (["simulate", "{d}/s", "--effect", "nosuch:x=1"], "unknown model extension 'nosuch' (known: axis_nonorthogonality"),
    (["simulate", "{d}/s", "--effect", "detector_tilt:foo=1"], "effect detector_tilt: unknown setting(s) foo (known: tau_x, tau_y)"),
    (["simulate", "{d}/s", "--effect", "detector_tilt:tau_x=abc"], "effect detector_tilt: tau_x: expected a finite number, got 'abc'"),
    (["simulate", "{d}/s", "--effect", "detector_tilt:tau_x"], "expected name=value"),
    (["simulate", "{d}/s", "--step", "0"], "argument --step: expected a finite number > 0, got '0'"),
    (["simulate", "{d}/s", "--half-width", "nan"], "argument --half-width: expected a finite number >= 0"),
    (["simulate", "{d}/s", "--half-width", "1e9"], "points per FOV, more than 1e+06"),
    (["simulate", "{d}/s", "--stand", "{d}/binary.yaml"], "binary.yaml:1:1: not a YAML file"),
    (["simulate", "{d}/s", "--stand", "{d}/empty.yaml"], "empty.yaml:1: not a stand file"),
    # montecarlo, compare-methods
    (["montecarlo", "--frames", "10,abc"], "argument --frames: expected an integer >= 1, got 'abc'"),
    (["montecarlo", "--trials", "0"], "argument --trials: expected an integer >= 1, got '0'"),
    (["compare-methods", "--half-width", "inf"], "argument --half-width: expected a finite number >= 0"),
    (["compare-methods", "--trials", "-3"], "argument --trials: expected an integer >= 1"),
    # design
    (["design", "--stand", "{d}/nosuch.yaml", "--out", "{d}/dz"], "nosuch.yaml: no such file"),
    (["design", "--stand", "{stand}", "--out", "{d}/dz"], "no nominal.multifov block with sensor FOVs"),
    (["design", "--stand", "{paper_stand}", "--out", "{d}/dz", "--margin", "0"], "argument --margin: expected a finite number > 0"),
    (["design", "--stand", "{paper_stand}", "--out", "{d}/dz", "--targets", "f"], "argument --targets: expected NAME=VALUE"),
    (["design", "--stand", "{paper_stand}", "--out", "{d}/dz", "--targets", "g[1]=1e-4"], "--targets g[1]: no such quantity"),
    (["design", "--stand", "{paper_stand}", "--out", "{d}/dz", "--effect-scale", "nosuch=2"], "--effect-scale nosuch: no such effect"),
    (["design", "--stand", "{paper_stand}", "--out", "{d}/dz", "--a-priori", "yaw=0.1"], "--a-priori yaw: no such input"),
    (["design", "--stand", "{paper_stand}", "--out", "{d}/dz", "--a-priori", "star_deg=-1"], "--a-priori star_deg=-1: a half-width (and k) must be > 0"),
    (["design", "--stand", "{paper_stand}", "--out", "{d}/dz", "--a-priori", "q1=abc"], "argument --a-priori: expected a finite number, got 'abc'"),
    (["design", "--stand", "{paper_stand}", "--out", "{d}/dz", "--trials", "-1"], "--trials -1: must be >= 0"),
    (["design", "--stand", "{paper_stand}", "--out", "{d}/dz", "--scheduler", "bogus"],
     "argument --scheduler: expected tcp://HOST:PORT, got 'bogus' (missing port number in address 'bogus')"),
    (["design", "--stand", "{paper_stand}", "--out", "{d}/dz", "--scheduler", "tcp://h:x"], "argument --scheduler: expected tcp://HOST:PORT"),
    # sky
    (["sky", "solve", "{d}/nosuch.tiff"], "nosuch.tiff: no such file — no frame solved, nothing to solve"),
    (["sky", "solve", "{d}/binary.tiff", "--fov-deg", "-1"], "argument --fov-deg: expected a finite number > 0 and <= 180"),
    (["sky", "solve", "{d}/binary.tiff", "--gain", "-3"], "argument --gain: expected 'auto' or a number > 0 (e-/ADU), got '-3'"),
    (["sky", "calibrate", "{d}/binary.tiff", "--json", "{d}/k.json"], "binary.tiff: cannot read image (TiffFileError: not a TIFF file"),
    (["sky", "evaluate", "{d}/nosuch.tiff", "--model", "{d}/junk.json", "--json", "{d}/e.json"],
     "junk.json: not a sky-calibration/1 document — give the OUT.json that 'metrostand sky calibrate' wrote"),
    (["sky", "evaluate", "{d}/nosuch.tiff", "--model", "{d}/notjson.json", "--json", "{d}/e.json"],
     "notjson.json:2:12: not JSON (Expecting value) — give the OUT.json that 'metrostand sky calibrate' wrote"),
    (["sky", "evaluate", "{d}/nosuch.tiff", "--model", "{d}/binary.yaml", "--json", "{d}/e.json"], "not a JSON file"),
    (["sky", "centroid-accuracy", "{d}/nosuch.tiff"], "nosuch.tiff: no such file"),
    # emulate, plugins
    (["emulate", "nosuch"], "unknown emulator 'nosuch'"),
    (["validate", "{d}/emu_fault_stand.yaml"], "emu_fault_stand.yaml:23:34: devices.turntable.settings.emulator.faults[0].kind: "
     f"expected one of {KNOWN_FAULTS}, got 'interlok'"),  # checked whatever the plugin's own schema says of its emulator block
    (["run", str(PROC), "--stand", "{d}/emu_fault_stand.yaml", "--out", "{d}/fault.mcap"],
     "emu_fault_stand.yaml:23:34: devices.turntable.settings.emulator.faults[0].kind: expected one of"),
    (["emulate", "modbus_turntable", "--settings", "{d}/binary.yaml"], "binary.yaml:1:1: not a YAML file"),
    (["emulate", "modbus_turntable", "--settings", "{d}/nosuch.yaml"], "nosuch.yaml: no such file"),
    (["emulate", "scpi_turntable", "--listen", "{busy}"], "--listen {busy}: cannot listen there: Address already in use — give --listen another"),
    (["emulate", "star_simulator", "--listen", "{busy}"], "--listen {busy}: cannot listen there: Address already in use — give --listen another"),
    (["emulate", "modbus_turntable", "--listen", "{busy}"], "--listen {busy}: cannot listen there: Address already in use — give --listen another"),
    (["emulate", "telemetry_sensor", "--listen", "{busy}"], "--listen {busy}: cannot listen there: Address already in use — give --listen another"),
    (["emulate", "imu", "--listen", "{busy}"], "--listen {busy}: cannot listen there: Address already in use — give --listen another"),
    (["emulate", "scpi_turntable", "--listen", "127.0.0.1:0", "--settings", "{d}/emu_fault.yaml"], "emu_fault.yaml:2:12: setting faults[0].kind: "
     f"expected one of {KNOWN_FAULTS}, got 'bogus'"),
    (["emulate", "modbus_turntable", "--listen", "127.0.0.1:0", "--settings", "{d}/emu_speed.yaml"],
     "emu_speed.yaml:1:8: setting speed: expected number, got str 'fast' — fix that setting (the modbus_turntable emulator's "
     "settings: docs/hardware.md)"),
    (["emulate", "scpi_turntable", "--listen", "127.0.0.1:0", "--settings", "{d}/emu_nan.yaml"],
     "emu_nan.yaml:2:11: setting settle_s: nan is not a finite number — write a finite value (no .nan, .inf)"),
    (["emulate", "imu", "--listen", "127.0.0.1:0", "--settings", "{d}/emu_imu_truth.yaml"], "emu_imu_truth.yaml: emulator settings: "),
    (["emulate", "scpi_turntable", "--listen", "127.0.0.1:0", "--settings", "{d}/emu_typo.yaml"],
     "emu_typo.yaml:2:1: setting settle: unknown key 'settle', did you mean 'settle_s'? (expected one of: faults, idn, limits, "
     "rate_noise_deg_s, settle_s, speed) — fix that setting (the scpi_turntable emulator's settings: docs/hardware.md)"),
    (["run", "{d}/no_capture.yaml", "--stand", "{d}/two_serials_stand.yaml", "--out", "{d}/two_serials.mcap"],
     "device 'imu': settings serial 'LAB-1' and emulator.serial 'LAB-2' name two units — give the unit's serial once"),
    (["validate", "{d}/emu_typo_stand.yaml"], "emu_typo_stand.yaml:41:9: devices.sensor.settings.emulator.centroid_sigma: unknown "
     "key 'centroid_sigma', did you mean 'centroid_sigma_px'?"),
    (["emulate", "scpi_turntable", "--listen", "abc"], "--listen abc: expected host:port with a port number 0..65535, got 'abc'"),
    (["emulate", "imu", "--listen", "127.0.0.1:99999"], "expected host:port with a port number 0..65535"),
    (["plugins", "--nosuch"], "unrecognized arguments: --nosuch"),
    # archive, history (plugins/archive)
    (["archive", "add", "{d}/nosuch.mcap", "--db", "{d}/a.sqlite"], "nosuch.mcap: no such file"),
    (["archive", "add", "{d}/copy.mcap", "--serial", "OTHER-7", "--db", "{d}/copies.sqlite"],
     "copy.mcap: --serial OTHER-7 contradicts run #1, whose log this is: it is of star_sensor SIM-MFOV-1 — give --serial "
     "SIM-MFOV-1 or none"),
    (["archive", "add", "{d}/tiny.mcap", "--db", "{d}/a.sqlite"], "tiny.mcap: is not an MCAP file"),
    (["archive", "add", "{d}/junk.json", "--db", "{d}/a.sqlite"], "junk.json: not a calibration document (format 'something else')"),
    (["archive", "add", "{d}/binary.yaml", "--db", "{d}/a.sqlite"], "neither a run log, a calibration document nor a certificate"),
    (["archive", "add", "{d}/cal_no_f.json", "--serial", "S1", "--db", "{d}/a.sqlite"],
     "cal_no_f.json: parameters.fovs.2: no f (required by multifov-calibration/1) — give the multifov-calibration/1 document"),
    (["archive", "list", "--db", "nosuch://x"], "'nosuch://x' is not a database URL"),
    (["archive", "verify", "--db", "{d}/binary.yaml"], "cannot open the archive sqlite:///"),
    (["archive", "serve", "--db", "{d}/nosuch.sqlite"], "nosuch.sqlite: no archive at this path — create it with `metrostand archive add"),
    (["archive", "list", "--db", "{d}/nosuch.sqlite"], "nosuch.sqlite: no archive at this path — create it with `metrostand archive add"),
    (["archive", "verify", "--db", "{d}/nosuch.sqlite"], "nosuch.sqlite: no archive at this path — create it with `metrostand archive add"),
    (["history", "SN1", "--db", "{d}/nosuch.sqlite"], "nosuch.sqlite: no archive at this path — create it with `metrostand archive add"),
    (["archive", "serve", "--port", "70000"], "argument --port: expected a port number 0..65535, got '70000'"),
    (["history", "NOSUCH", "--db", "{d}/a.sqlite"], "no sensor with serial 'NOSUCH' in the archive"),
    (["run", "{proc}", "--stand", "{stand}", "--out", "{d}/dead.mcap", "--archive", "nosuch://x"], "'nosuch://x' is not a database URL"),
]


@pytest.fixture(scope="module")
def busy() -> str:
    """``host:port`` of a real listening TCP socket, held for the module: an address an emulator cannot take."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen(1)
        yield f"127.0.0.1:{s.getsockname()[1]}"


def _argv(template: list[str], d: Path, busy: str = "") -> list[str]:
    return [a.format(d=d, proc=PROC, stand=STAND, paper_proc=PAPER_PROC, paper_stand=PAPER_STAND, accept=ACCEPT, imu_proc=IMU_PROC,
                     imu_stand=IMU_STAND, busy=busy) for a in template]


def _name(argv: list[str]) -> str:
    """The command as the error line names it (``sky solve``, ``imu import`` for those plugins' sub-commands)."""
    return " ".join(argv[:2] if argv[0] in ("sky", "imu", "archive") else argv[:1])


def _check(argv: list[str], code: int, out: str, err: str, expected: str) -> None:
    assert "Traceback" not in out + err, err
    assert code == 2, f"exit {code}: {err}"
    lines = err.strip().splitlines()
    assert len(lines) == 1, f"expected one line, got {len(lines)}:\n{err}"
    assert re.match(rf"^metrostand {re.escape(_name(argv))}: \S.*", lines[0]), lines[0]
    assert expected in lines[0], lines[0]


@pytest.mark.parametrize("template,expected", CASES, ids=[" ".join(t[:2]) + f" #{i}" for i, (t, _) in enumerate(CASES)])
def test_bad_input_is_one_line_and_status_2(template, expected, bad, busy, capsys, monkeypatch):
    monkeypatch.chdir(bad)  # a default output path would land here, never in the repository
    argv = _argv(template, bad, busy)
    try:
        code = cli.main(argv)
    except SystemExit as exc:  # argparse's usage errors
        code = exc.code
    out, err = capsys.readouterr()
    _check(argv, code, out, err, expected.replace("{busy}", busy))
    assert not (bad / "dead.mcap").exists()  # a stand that does not start leaves no run log


def _leaves(parser: argparse.ArgumentParser, prefix: tuple[str, ...] = ()) -> set[tuple[str, ...]]:
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not subs:
        return {prefix}
    return {leaf for a in subs for name, p in a.choices.items() for leaf in _leaves(p, prefix + (name,))}


def test_every_command_has_a_case():
    """Each sub-command (and sky's sub-commands) the parser offers has a bad-input case above."""
    commands = _leaves(cli.build_parser()[0])
    covered = {tuple(t[:len(c)]) for t, _ in CASES for c in commands}
    missing = sorted(" ".join(c) for c in commands if c not in covered)
    assert not missing, f"sub-commands without a bad-input case in {Path(__file__).name}: {', '.join(missing)}"
    assert len(CASES) >= 30 and {"run", "validate", "replay", "recover", "export", "calibrate", "diagnose", "simulate",
                                 "montecarlo", "compare-methods", "emulate", "plugins"} <= {c[0] for c in commands}


def _entry_point() -> list[str]:
    script = Path(sys.executable).with_name("metrostand")
    return [str(script)] if script.exists() else [sys.executable, "-m", "metrostand.cli"]


@pytest.mark.parametrize("template,expected", [
    (["diagnose", "{d}/nosuch.yaml", "--json", "{d}/g.json"], "nosuch.yaml: no such file"),
    (["simulate", "{d}/s", "--effect", "detector_tilt:tau_x=abc"], "tau_x: expected a finite number"),
    (["validate", "{d}/binary.yaml"], "not a YAML file"),
    (["run", "{d}/power.yaml", "--stand", "{paper_stand}", "--dry-run"], "exponent"),
    (["emulate", "modbus_turntable", "--listen", "{busy}"], "cannot listen there: Address already in use"),
])
def test_the_installed_command_prints_one_line(template, expected, bad, busy):
    argv = _argv(template, bad, busy)
    r = subprocess.run(_entry_point() + argv, capture_output=True, text=True, stdin=subprocess.DEVNULL, cwd=bad, timeout=300)
    _check(argv, r.returncode, r.stdout, r.stderr, expected)


def test_debug_shows_the_traceback(bad, capsys):
    with pytest.raises(Exception, match="no such file"):
        cli.main(["diagnose", str(bad / "nosuch.yaml"), "--json", str(bad / "g.json"), "--debug"])


def test_a_bug_is_one_line_with_status_1(bad, capsys, monkeypatch):
    """An exception the project does not expect is named a bug, with the way to its traceback."""
    import metrostand.validation

    def broken(data):
        raise ZeroDivisionError("division by zero\nsecond line")

    monkeypatch.setattr(metrostand.validation, "detect_kind", broken)
    assert cli.main(["validate", str(PROC)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["metrostand validate: internal error ZeroDivisionError: division by zero — this is a bug in metrostand "
                   "or a plugin; run again with --debug for the traceback and report it"]


def test_simulate_help_lists_every_effect_with_units(capsys):
    from metrostand.registry import default_registry

    with pytest.raises(SystemExit):
        cli.main(["simulate", "--help"])
    out = capsys.readouterr().out
    for eid, ext in default_registry().all("model_extensions").items():
        assert f"  {eid}: " in out
        for p in getattr(ext.factory, "global_params", ()) + getattr(ext.factory, "fov_params", ()):
            assert re.search(rf"{p.name}(\[FOV\])? \({re.escape(p.unit)}\)", out), (eid, p.name)


def test_dry_run_says_time_on_the_real_stand(capsys):
    assert cli.main(["run", str(PROC), "--stand", str(STAND), "--dry-run"]) == 0
    assert "of time on the real stand" in capsys.readouterr().out


def test_limit_violations_once_per_step_with_a_count(capsys):
    """A grid beyond the limits: one line per step with its file and line, the first bad target and how many more."""
    code = cli.main(["run", str(PAPER_PROC), "--stand", str(PAPER_STAND), "--dry-run", "--set", "half_width_deg=40",
                     "--set", "step_deg=2"])
    out, err = capsys.readouterr()
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 3  # one per FOV of the loop's grid step
    for fov, line in zip((1, 2, 3), lines):
        assert re.match(rf"metrostand run: {re.escape(str(PAPER_PROC))}:24:11: step steps\[1\]\.loop\[fov={fov}\]\.steps\[1\]\.grid, "
                        r"point \d+: stage 'turntable' axis outer target 62 deg outside the soft limits \[-60, 60\] deg "
                        r"\(and 204 more of this step\)", line), line
    assert "REJECTED: 615 violation(s) of the stand's limits in 3 step(s)" in out


@pytest.mark.parametrize("command", ["calibrate", "diagnose"])
def test_a_cut_run_log_without_a_fov_names_the_log_and_what_to_do(command, bad, capsys):
    """A run killed in FOV 2 (no point of FOV 3): after the warning that it ends early, the one error line names the
    run log, how many calibration points of FOV 3 it holds against those needed, and what to do."""
    code = cli.main([command, str(bad / "cut.mcap"), "--json", str(bad / f"{command}-cut.json")])
    out, err = capsys.readouterr()
    lines = err.strip().splitlines()
    assert code == 2 and "Traceback" not in out + err and len(lines) == 2, err
    assert lines[0].startswith(f"metrostand {command}: warning: {bad / 'cut.mcap'}: ends after point 90"), lines[0]
    assert lines[1] == (f"metrostand {command}: {bad / 'cut.mcap'}: too few points to determine yaw[3], pitch[3], roll[3], f[3], x0[3], "
                        "y0[3] (no points in FOV 3; points per FOV: {1: 40, 2: 33, 3: 0}) — the run log holds 0 calibration points of "
                        "FOV 3 (3 needed): recover or resume it if the run was cut short (metrostand recover / run … --resume), else "
                        "re-run with more points of that FOV"), lines[1]


def test_a_budget_of_a_cut_run_log_without_a_fov_names_the_log_and_what_to_do(bad, capsys):
    """As calibrate and diagnose (above): one line naming the log, the points of FOV 3 against those needed, the remedy
    (the budget states a log's missing points itself, so the warning is not printed twice)."""
    code = cli.main(["budget", str(bad / "cut.mcap"), "--stand", str(PAPER_STAND), "--json", str(bad / "budget-cut.json")])
    out, err = capsys.readouterr()
    lines = err.strip().splitlines()
    assert code == 2 and "Traceback" not in out + err and len(lines) == 1, err
    assert lines[0].startswith(f"metrostand budget: {bad / 'cut.mcap'}: too few points to determine yaw[3], "), lines[0]
    assert lines[0].endswith("— the run log holds 0 calibration points of FOV 3 (3 needed): recover or resume it if the run "
                             "was cut short (metrostand recover / run … --resume), else re-run with more points of that FOV")


def test_emulate_on_its_busy_default_port_says_so(bad):
    """`metrostand emulate scpi_turntable` (no --listen) while its default port 5025 is taken: one line naming the
    address as the default and the way out, status 2 (the installed command; 5025 held here unless already in use)."""
    holder = socket.socket()
    holder.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as the emulator: a TIME_WAIT left on 5025 does not count
    try:
        holder.bind(("127.0.0.1", 5025))
        holder.listen(1)
    except OSError:  # taken already by another program: busy all the same
        pass
    try:
        argv = ["emulate", "scpi_turntable"]
        r = subprocess.run(_entry_point() + argv, capture_output=True, text=True, stdin=subprocess.DEVNULL, cwd=bad, timeout=300)
    finally:
        holder.close()
    _check(argv, r.returncode, r.stdout, r.stderr, "127.0.0.1:5025 (the default --listen of scpi_turntable): cannot listen there: "
           "Address already in use — give --listen another address")


def test_design_on_a_scheduler_nobody_serves_says_so(bad):
    """`metrostand design --scheduler tcp://127.0.0.1:PORT` where nobody serves (a port held bound, not listening: each
    connection is refused): one line before any work (no progress line), status 2, no traceback (dask's Client.__del__
    printed one); dask retries a refused connection for parallel.CONNECT_TIMEOUT_S."""
    with socket.socket() as held:
        held.bind(("127.0.0.1", 0))
        address = f"tcp://127.0.0.1:{held.getsockname()[1]}"
        argv = ["design", "--stand", str(PAPER_STAND), "--out", str(bad / "dz"), "--scheduler", address]
        r = subprocess.run(_entry_point() + argv, capture_output=True, text=True, stdin=subprocess.DEVNULL, cwd=bad, timeout=300)
    _check(argv, r.returncode, r.stdout, r.stderr, f"no dask scheduler answers at {address} — start one with 'dask scheduler "
           f"--host 127.0.0.1 --port {address.rsplit(':', 1)[1]}' (or dask-jobqueue, Kubernetes) or leave --scheduler out")
    assert not (bad / "dz").exists()
