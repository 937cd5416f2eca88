"""IMU inputs that contradict the data, and the error lines of bad inputs (QA findings 6 and 15).

Every refusal is one line ``metrostand CMD: FILE:LINE[:COL]: field: what — what to do``; inputs that parse but
contradict the data (a sample rate the time column denies, overlapping or too short sections, counts without
nominal scales) are refused, and a calibration whose scale factors lie far from their nominal is SUSPECT (exit 3)
naming the likely causes.
"""
from __future__ import annotations

import json
import re

import numpy as np
import pytest

from metrostand.cli import main
from metrostand.plugins.imu.dataset import write_dataset
from metrostand.plugins.imu.simulate import design, simulate, true_parameters

from shared_data import shared_data

IMU = shared_data() / "imu"
SESSION, SECTIONS = IMU / "example_ferraris_session.csv", IMU / "example_ferraris_session_list.json"
real = pytest.mark.skipif(not SESSION.is_file(), reason=f"the real IMU session is not in {IMU}")
RATE = "102.4"
ONE_LINE = re.compile(r"^metrostand \w+( \w+)?: \S+:\d+(:\d+)?: [\w.]+: \S.* — \S.*$")


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    ds = simulate(design("faces6_rates", static_s=0.5, rate_s=0.3, rates=(10.0,)), true_parameters(np.random.default_rng(0)),
                  fs=100.0, seed=1)
    return write_dataset(ds, tmp_path_factory.mktemp("imu") / "ds").parent


def _copy(src, dst, yaml_edit=None, csv_edit=None):
    dst.mkdir(parents=True)
    text = (src / "dataset.yaml").read_text()
    (dst / "dataset.yaml").write_text(yaml_edit(text) if yaml_edit else text)
    lines = (src / "samples.csv").read_text().splitlines(keepends=True)
    (dst / "samples.csv").write_text("".join(csv_edit(lines) if csv_edit else lines))
    return dst


def _one_line(capsys, argv, status=2):
    assert main(argv) == status
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and ONE_LINE.match(err[0]), err
    return err[0]


def _calibrate(capsys, data, tmp_path):
    status = main(["calibrate", str(data), "--json", str(tmp_path / "cal.json")])
    return status, capsys.readouterr().out


def _cell(line, column, value):
    head = "t_s,segment,kind,outer_deg,middle_deg,inner_deg,outer_dps,middle_dps,inner_dps,acc_x,acc_y,acc_z,gyr_x,gyr_y,gyr_z,role"
    cells = line.rstrip("\n").split(",")
    cells[head.split(",").index(column)] = value
    return ",".join(cells) + "\n"


# -- finding 15: the error lines --------------------------------------------------------------------
def test_not_finite_sample_has_a_remedy(small, tmp_path, capsys):
    bad = _copy(small, tmp_path / "b", csv_edit=lambda L: L[:8] + [_cell(L[8], "acc_y", "nan")] + L[9:])
    line = _one_line(capsys, ["calibrate", str(bad), "--json", str(tmp_path / "c.json")])
    assert "samples.csv:9: acc_y: not finite" in line


def test_truncated_csv_names_its_line(small, tmp_path, capsys):
    bad = _copy(small, tmp_path / "b", csv_edit=lambda L: L[:40] + [L[40][: len(L[40]) // 2]])
    line = _one_line(capsys, ["calibrate", str(bad), "--json", str(tmp_path / "c.json")])
    assert "samples.csv:41:" in line and "the header has 16" in line


def test_unknown_unit_names_the_descriptor_line(small, tmp_path, capsys):
    bad = _copy(small, tmp_path / "b", yaml_edit=lambda t: t.replace("acc: m/s^2", "acc: g", 1))
    line = _one_line(capsys, ["calibrate", str(bad), "--json", str(tmp_path / "c.json")])
    n = next(i for i, l in enumerate((bad / "dataset.yaml").read_text().splitlines(), 1) if "acc: g" in l)
    assert f"dataset.yaml:{n}:" in line and "sensor.units.acc: unit 'g'" in line


def test_unknown_kind_lists_the_kinds(small, tmp_path, capsys):
    bad = _copy(small, tmp_path / "b", csv_edit=lambda L: L[:10] + [_cell(L[10], "kind", "statik")] + L[11:])
    line = _one_line(capsys, ["calibrate", str(bad), "--json", str(tmp_path / "c.json")])
    assert "samples.csv:11: kind: 'statik'" in line and "write one of static, rate, rotation, transition" in line


def _sections(tmp_path, **changes):
    doc = json.loads(SECTIONS.read_text())
    doc.update(changes)
    path = tmp_path / "sections.json"
    path.write_text(json.dumps(doc, indent=1))
    return path


def _import(tmp_path, sections, *extra):
    return ["imu", "import", str(SESSION), "--sections", str(sections), "--sample-rate-hz", RATE, *extra,
            "--out", str(tmp_path / "out")]


def _json_line(path, key):
    return next(i for i, l in enumerate(path.read_text().splitlines(), 1) if f'"{key}"' in l)


@real
@pytest.mark.parametrize("name, start, end, words", [
    ("y_a", 4152, 3740, "range 4152..3740 is reversed"),  # finding 15: not "outside the samples"
    ("x_a", 1200, 2361, "range 1200..2361 overlaps section 'x_p' (540..1271)"),  # finding 6
    ("z_a", 5376, 5381, "range 5376..5381 has 5 sample(s), at least 10"),  # finding 6: here, not in samples.csv
])
def test_bad_section_is_refused_at_its_json_line(name, start, end, words, tmp_path, capsys):
    s = _sections(tmp_path, **{name: {"start": start, "end": end}})
    line = _one_line(capsys, _import(tmp_path, s))
    assert f"sections.json:{_json_line(s, name)}:" in line and f"{name}: {words}" in line


@real
def test_session_errors_name_their_line(tmp_path, capsys):
    lines = SESSION.read_text().splitlines(keepends=True)
    (tmp_path / "nan.csv").write_text("".join(lines[:700] + [lines[700].replace(lines[700].split(",")[2], "nan", 1)] + lines[701:]))
    line = _one_line(capsys, ["imu", "import", str(tmp_path / "nan.csv"), "--sections", str(SECTIONS), "--sample-rate-hz", RATE,
                              "--out", str(tmp_path / "o1")])
    assert "nan.csv:701: gyr_y: empty or not a number" in line
    (tmp_path / "cut.csv").write_text("".join(lines[:3000] + [lines[3000][:12]]))
    line = _one_line(capsys, ["imu", "import", str(tmp_path / "cut.csv"), "--sections", str(SECTIONS), "--sample-rate-hz", RATE,
                              "--out", str(tmp_path / "o2")])
    assert "cut.csv:3001:" in line and "the file ends inside this line" in line


# -- finding 6: inputs that contradict the data -----------------------------------------------------
def test_descriptor_rate_against_the_time_column(small, tmp_path, capsys):
    bad = _copy(small, tmp_path / "b", yaml_edit=lambda t: t.replace("sample_rate_hz: 100.0", "sample_rate_hz: 400", 1))
    line = _one_line(capsys, ["imu", "allan", str(bad), "--json", str(tmp_path / "a.json")])
    assert "sensor.sample_rate_hz: 400 Hz" in line and "(100 Hz)" in line
    near = _copy(small, tmp_path / "n", yaml_edit=lambda t: t.replace("sample_rate_hz: 100.0", "sample_rate_hz: 101", 1))
    assert main(["imu", "allan", str(near), "--json", str(tmp_path / "n.json")]) == 0  # within the 2 % stated


def test_counts_without_nominal_scales(small, tmp_path, capsys):
    bad = _copy(small, tmp_path / "b", yaml_edit=lambda t: t.replace("acc: m/s^2", "acc: counts", 1))
    line = _one_line(capsys, ["calibrate", str(bad), "--json", str(tmp_path / "c.json")])
    assert "sensor.units.acc: acc in counts but no nominal.acc_scale" in line


@pytest.mark.parametrize("unit,acc_counts,gyr_counts", [("m/s² and deg/s", 1.0, 1.0), ("g and rad/s", 1 / 9.81, 0.0174533)])
def test_counts_that_are_not_counts_are_refused(unit, acc_counts, gyr_counts, tmp_path, capsys):
    """``--units counts`` on a session already in physical units (here in ``unit``) was imported with nominal scales
    of about 1 and calibrated as counts: accelerometer scales below 2 counts per m/s² are refused (docs/imu.md)."""
    from imu_sessions import ferraris_session

    csv, sections = ferraris_session(tmp_path, acc_counts, gyr_counts)
    argv = ["imu", "import", str(csv), "--sections", str(sections), "--sample-rate-hz", "100", "--units", "counts",
            "--out", str(tmp_path / "o")]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    shown = ", ".join(f"{acc_counts:.3g}" for _ in range(3))
    assert err == [f"metrostand imu import: {csv}: --units counts: the accelerometer scales estimated from the statics, "
                   f"{shown} counts per m/s² (x, y, z), are implausible for counts (fewer than 2 per m/s², docs/imu.md): "
                   "the outputs look like m/s² already — import it with --units si (acc m/s², gyro deg/s)"], err
    assert not (tmp_path / "o").exists()


def test_counts_of_a_coarse_accelerometer_are_imported(tmp_path):
    """The rule's margin: 21 counts per g (a 6-bit part at ±1.5 g, about 2.1 per m/s²) still imports as counts."""
    from metrostand.plugins.imu.dataset import read_dataset

    from imu_sessions import ferraris_session

    csv, sections = ferraris_session(tmp_path, 21 / 9.81, 14.3)
    assert main(["imu", "import", str(csv), "--sections", str(sections), "--sample-rate-hz", "100", "--units", "counts",
                 "--out", str(tmp_path / "o")]) == 0
    scales = read_dataset(tmp_path / "o").nominal_scales
    assert scales[0] == pytest.approx([21 / 9.81] * 3, rel=1e-4) and scales[1] == pytest.approx([14.3 * 180 / np.pi] * 3, rel=1e-3)


@real
def test_the_real_session_in_si_is_refused_as_counts(tmp_path, capsys):
    assert main(["imu", "import", str(SESSION), "--sections", str(SECTIONS), "--sample-rate-hz", RATE, "--units", "counts",
                 "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "scales estimated from the statics, 0.997, 1, 1.02 counts per m/s²" in err[0], err


def test_wrong_units_make_the_result_suspect(small, tmp_path, capsys):
    ok, out = _calibrate(capsys, small, tmp_path / "ok")
    assert ok == 0 and "far from the nominal" not in out
    bad = _copy(small, tmp_path / "b", yaml_edit=lambda t: t.replace("gyr: rad/s", "gyr: deg/s", 1))
    status, out = _calibrate(capsys, bad, tmp_path)
    first = out.splitlines()[0]
    assert status == 3 and first.startswith("metrostand calibrate: SUSPECT RESULT: gyr.s_x 0.01")
    assert "far from the nominal scale" in first and all(w in first for w in ("units", "sample rate", "swapped"))
    doc = json.loads((tmp_path / "cal.json").read_text())
    assert not doc["checks"]["scales"]["ok"] and {f["parameter"] for f in doc["checks"]["scales"]["far"]} == {
        "gyr.s_x", "gyr.s_y", "gyr.s_z"}


@real
@pytest.mark.parametrize("how", ["swapped", "rate"])
def test_swapped_positions_or_wrong_rate_make_the_session_suspect(how, tmp_path, capsys):
    doc = json.loads(SECTIONS.read_text())
    if how == "swapped":
        s, rate = _sections(tmp_path, x_p=doc["x_a"], x_a=doc["x_p"]), RATE
    else:
        s, rate = SECTIONS, "1024"
    assert main(["imu", "import", str(SESSION), "--sections", str(s), "--sample-rate-hz", rate, "--out", str(tmp_path / "o")]) == 0
    capsys.readouterr()
    status, out = _calibrate(capsys, tmp_path / "o", tmp_path)
    far = {f["parameter"] for f in json.loads((tmp_path / "cal.json").read_text())["checks"]["scales"]["far"]}
    assert status == 3 and "far from the nominal scale" in out.splitlines()[0]
    assert far == ({"acc.s_x"} if how == "swapped" else {"gyr.s_x", "gyr.s_y", "gyr.s_z"})


@real
def test_short_section_of_a_part_column_is_refused_at_its_line(tmp_path, capsys):
    lines = SESSION.read_text().splitlines()
    doc = json.loads(SECTIONS.read_text())
    part = [""] * (len(lines) - 1)
    for name, r in doc.items():
        for i in range(r["start"], r["end"] if name != "y_p" else r["start"] + 4):
            part[i] = name
    (tmp_path / "part.csv").write_text("\n".join([lines[0] + ",part"] + [f"{l},{p}" for l, p in zip(lines[1:], part)]) + "\n")
    line = _one_line(capsys, ["imu", "import", str(tmp_path / "part.csv"), "--sample-rate-hz", RATE, "--out", str(tmp_path / "o")])
    assert f"part.csv:{doc['y_p']['start'] + 2}: part: section 'y_p' has 4 sample(s)" in line
