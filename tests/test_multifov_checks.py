"""Obviously wrong results do not pass quietly: a gross outlier frame or swapped u/v columns are named in the
first line of ``calibrate``'s output (exit status 3, ``checks`` in the JSON and the report), duplicated rows
are refused with their lines, and clean data on the same grid pass both checks."""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from metrostand.cli import main

GRID = ["--step", "1", "--frames", "5", "--seed", "4"]  # 3 FOVs x 81 points x 5 frames = 1215 frames


@pytest.fixture(scope="module")
def clean(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("clean")
    assert main(["simulate", str(d / "ds"), *GRID]) == 0
    return d / "ds" / "dataset.yaml"


def _edited(src: Path, dst: Path, edit) -> Path:
    """A copy of the data set in ``dst`` with its CSV lines passed through ``edit(lines) -> lines``."""
    dst.mkdir()
    shutil.copy(src, dst / src.name)
    lines = (src.parent / "observations.csv").read_text().splitlines()
    (dst / "observations.csv").write_text("\n".join(edit(lines)) + "\n")
    return dst / src.name


def _calibrate(ds: Path, out: Path, capsys, *extra: str) -> tuple[int, list[str], dict]:
    capsys.readouterr()
    rc = main(["calibrate", str(ds), "--json", str(out), *extra])
    stdout = capsys.readouterr().out.splitlines()
    return rc, stdout, json.loads(out.read_text()) if out.exists() else {}


def test_clean_data_pass_both_checks(clean, tmp_path, capsys):
    rc, out, doc = _calibrate(clean, tmp_path / "c.json", capsys, "--report", str(tmp_path / "rep"))
    assert rc == 0 and out[0].startswith("paper3: rms") and "SUSPECT" not in "\n".join(out)
    c = doc["checks"]
    assert c["ok"] and c["chi2"]["checked"] and c["chi2"]["band"][0] < c["chi2"]["chi2_dof"] < c["chi2"]["band"][1]
    assert c["outliers"]["count"] == 0 and 5.0 < c["outliers"]["threshold_sigma"] < 5.2
    assert "- checks passed: χ²/dof" in (tmp_path / "rep" / "summary.md").read_text()


def _spoil(lines):  # line 601 of the CSV (FOV 2, point 38, frame 4): u + 500 px
    cells = lines[600].split(",")
    cells[7] = str(float(cells[7]) + 500.0)
    return lines[:600] + [",".join(cells)] + lines[601:]


def test_one_gross_outlier_frame_is_named_in_the_first_line(clean, tmp_path, capsys):
    ds = _edited(clean, tmp_path / "out", _spoil)
    rc, out, doc = _calibrate(ds, tmp_path / "o.json", capsys, "--report", str(tmp_path / "rep"))
    assert rc == 3
    first = out[0]
    assert first.startswith("metrostand calibrate: SUSPECT RESULT: χ²/dof")
    assert "frames beyond 5.1σ" in first and first.index("FOV 2 point 38 frame 4 (observations.csv line 601) 49") < first.index(";", first.index("beyond"))
    assert first.endswith(f"`metrostand diagnose {ds} --json DIAGNOSIS.json`")
    worst = doc["checks"]["outliers"]["frames"][0]
    assert not doc["checks"]["ok"] and (worst["fov"], worst["point"], worst["frame"], worst["line"]) == (2, 38, 4, 601)
    assert doc["checks"]["chi2"]["chi2_dof"] > 1000
    assert (tmp_path / "rep" / "summary.md").read_text().splitlines()[2].startswith("**SUSPECT RESULT")


def test_the_diagnose_it_points_to_rejects_that_point(clean, tmp_path, capsys):
    """The outlier bends the plain fit so far that rejecting every point beyond the bound at once left FOV 2
    undetermined (a traceback); the diagnosis now rejects the worst point first."""
    ds = _edited(clean, tmp_path / "out", _spoil)
    assert main(["diagnose", str(ds), "--json", str(tmp_path / "d.json")]) == 0
    causes = {c["effect"]: c for c in json.loads((tmp_path / "d.json").read_text())["causes"]}
    assert causes["outliers"]["rejected"] == [{"fov": 2, "point": 38}]


def test_swapped_u_v_columns_are_flagged_in_the_first_line(tmp_path, capsys):
    assert main(["simulate", str(tmp_path / "ds"), "--builtin", "dual", "--step", "1", "--frames", "2"]) == 0

    def swap(lines):
        head = lines[0].split(",")
        i, j = head.index("u_px"), head.index("v_px")
        head[i], head[j] = head[j], head[i]
        return [",".join(head)] + lines[1:]

    ds = _edited(tmp_path / "ds" / "dataset.yaml", tmp_path / "sw", swap)
    rc, out, doc = _calibrate(ds, tmp_path / "s.json", capsys)
    assert rc == 3 and doc["metrics"]["residual_rms_px"] > 5
    assert out[0].startswith("metrostand calibrate: SUSPECT RESULT: χ²/dof") and "above: the model does not describe" in out[0]
    assert "largest residuals: FOV " in out[0] and "line " in out[0] and "metrostand diagnose" in out[0]


def test_duplicated_rows_are_refused_with_their_lines(clean, tmp_path, capsys):
    ds = _edited(clean, tmp_path / "dup", lambda lines: lines + lines[10:13])
    assert main(["calibrate", str(ds), "--json", str(tmp_path / "d.json")]) == 2
    err = capsys.readouterr().err
    assert "observations.csv:1217:3: frame: frame 4 of point 1 of FOV 1 appears twice: 3 duplicated rows, lines " \
           "1217 (= 11), 1218 (= 12), 1219 (= 13)" in err
    assert not (tmp_path / "d.json").exists()
