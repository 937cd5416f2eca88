"""multifov-dataset/1: round trip, averaging, and every rejection of docs/conventions.md §7 with its location."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from metrostand.plugins.multifov import protocols
from metrostand.plugins.multifov.dataset import DatasetError, load_any, read_dataset, write_dataset
from metrostand.plugins.multifov.simulate import simulate_dataset


@pytest.fixture(scope="module")
def written(tmp_path_factory) -> tuple[Path, object]:
    nominal, truth = protocols.builtin("dual")
    ds = simulate_dataset(nominal, truth, frames_per_point=3, seed=7, step_deg=2.0)
    d = tmp_path_factory.mktemp("ds")
    return write_dataset(ds, d), ds


def test_round_trip_is_exact_and_points_average_frames(written):
    path, ds = written
    back = load_any(path)
    assert np.array_equal(back.frames.uv_px, ds.frames.uv_px) and np.array_equal(back.frames.test, ds.frames.test)
    obs = back.points()
    assert len(obs) == len(ds.frames) // 3
    assert np.allclose(obs.sigma_px, 0.05 / np.sqrt(3))
    sel = (back.frames.fov == obs.fov[0]) & (back.frames.point == obs.point[0])
    assert np.allclose(obs.uv_px[0], back.frames.uv_px[sel].mean(0))
    assert obs.test.sum() == np.sum(obs.point % 5 == 4)
    assert abs(back.frame_sigma() - 0.05) < 0.005


def _corrupt(written, tmp_path: Path, edit) -> Path:
    path, _ = written
    lines = (path.parent / "observations.csv").read_text().splitlines()
    edit(lines)
    (tmp_path / "observations.csv").write_text("\n".join(lines) + "\n")
    (tmp_path / path.name).write_text(path.read_text())
    return tmp_path / path.name


def _cell(lines: list[str], line: int, column: str, value: str) -> None:
    header = lines[0].split(",")
    cells = lines[line - 1].split(",")
    cells[header.index(column)] = value
    lines[line - 1] = ",".join(cells)


def _reject(path: Path) -> DatasetError:
    with pytest.raises(DatasetError) as e:
        read_dataset(path)
    return e.value


def test_missing_column(written, tmp_path):
    def drop(lines):
        for i, ln in enumerate(lines):
            lines[i] = ",".join(c for j, c in enumerate(ln.split(",")) if j != 7)  # u_px
    e = _reject(_corrupt(written, tmp_path, drop))
    assert e.line == 1 and e.field == "u_px" and "missing column 'u_px'" in str(e)
    assert str(e).startswith(str(tmp_path / "observations.csv"))


def test_non_numeric_value(written, tmp_path):
    e = _reject(_corrupt(written, tmp_path, lambda ls: _cell(ls, 5, "v_px", "12.3.4")))
    assert (e.line, e.column, e.field) == (5, 9, "v_px") and "non-numeric value '12.3.4'" in str(e)
    assert str(e).startswith(f"{tmp_path / 'observations.csv'}:5:9: v_px:")


def test_non_finite_value(written, tmp_path):
    e = _reject(_corrupt(written, tmp_path, lambda ls: _cell(ls, 7, "t_s", "inf")))
    assert (e.line, e.column, e.field) == (7, 4, "t_s") and "non-finite value inf" in str(e)


def test_unknown_fov(written, tmp_path):
    e = _reject(_corrupt(written, tmp_path, lambda ls: _cell(ls, 3, "fov", "9")))
    assert (e.line, e.column) == (3, 1) and "unknown FOV id 9 (descriptor ids: 1, 2)" in str(e)


def test_centroid_outside_the_image(written, tmp_path):
    e = _reject(_corrupt(written, tmp_path, lambda ls: _cell(ls, 4, "u_px", "2048.5")))
    assert (e.line, e.column, e.field) == (4, 8, "u_px") and "centroid 2048.5 outside the image (0 .. 2048 px)" in str(e)


def test_frames_of_a_point_disagree_on_the_angles(written, tmp_path):
    e = _reject(_corrupt(written, tmp_path, lambda ls: _cell(ls, 4, "middle_deg", "1.5")))
    assert (e.line, e.column, e.field) == (4, 6, "middle_deg")
    assert "frames of point 0 of FOV 1 disagree on the turntable angles: 1.5 here" in str(e) and "on line 2" in str(e)


def test_blank_lines_keep_line_numbers(written, tmp_path):
    def edit(lines):
        lines.insert(2, "")
        _cell(lines, 6, "u_px", "-3")
    e = _reject(_corrupt(written, tmp_path, edit))
    assert e.line == 6 and "outside the image" in str(e)


def test_descriptor_errors_are_located(written, tmp_path):
    path, _ = written
    (tmp_path / "observations.csv").write_text((path.parent / "observations.csv").read_text())
    bad = path.read_text().replace("pixel_pitch_mm: 0.00552", "pixel_pitch_mm: fast")
    (tmp_path / "d.yaml").write_text(bad)
    e = _reject(tmp_path / "d.yaml")
    assert e.field == "sensor.pixel_pitch_mm" and e.line == 4 and "expected number" in str(e)
