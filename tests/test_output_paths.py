"""Command options are checked where they are given, before any work: output paths that cannot be written,
numbers that are not finite or out of range, and parameter names to hold fixed that the model does not have;
a data set descriptor with a number that is not finite is refused where it is read."""
from __future__ import annotations

import argparse

import pytest

from metrostand import cli
from metrostand.options import output_file, output_folder


def test_an_output_file_below_a_file_names_the_output_path(tmp_path):
    (tmp_path / "dataset.yaml").write_text("x: 1\n")
    given = str(tmp_path / "dataset.yaml" / "x.json")
    with pytest.raises(argparse.ArgumentTypeError) as exc:
        output_file(given)
    assert str(exc.value) == f"{given}: {tmp_path / 'dataset.yaml'} is a file, not a folder"


@pytest.mark.parametrize("given,problem", [("/proc/x.xml", "cannot create a file in /proc (No such file or directory)"),
                                           ("/proc/a/b/x.xml", "cannot create a file in /proc (No such file or directory)")])
def test_an_output_file_where_no_file_can_be_made_is_refused(given, problem):
    with pytest.raises(argparse.ArgumentTypeError) as exc:
        output_file(given)
    assert str(exc.value) == f"{given}: {problem}"


def test_an_output_file_may_be_new_in_new_folders_or_replace_a_file(tmp_path):
    assert output_file(str(tmp_path / "new" / "deeper" / "x.json")) == str(tmp_path / "new" / "deeper" / "x.json")
    (tmp_path / "old.json").write_text("{}")
    assert output_file(str(tmp_path / "old.json")) == str(tmp_path / "old.json")
    assert not (tmp_path / "new").exists() and sorted(p.name for p in tmp_path.iterdir()) == ["old.json"]  # no probe left


def test_an_output_folder_is_not_a_file_and_can_be_written(tmp_path):
    (tmp_path / "f").write_text("")
    with pytest.raises(argparse.ArgumentTypeError, match="f: is a file, expected a folder to write into"):
        output_folder(str(tmp_path / "f"))
    with pytest.raises(argparse.ArgumentTypeError, match="is a file, not a folder"):
        output_folder(str(tmp_path / "f" / "sub"))
    with pytest.raises(argparse.ArgumentTypeError, match="is a folder, expected the file to write"):
        output_file(str(tmp_path))
    assert output_folder(str(tmp_path)) == str(tmp_path) and output_folder(str(tmp_path / "a" / "b")) == str(tmp_path / "a" / "b")


def _main(argv: list[str], capsys) -> tuple[int, str]:
    try:
        code = cli.main([str(a) for a in argv])
    except SystemExit as exc:
        code = exc.code
    return code, capsys.readouterr().err


def test_calibrate_json_below_the_input_file_blames_the_output_path(tmp_path, capsys):
    assert cli.main(["simulate", str(tmp_path / "small"), "--frames", "2", "--half-width", "0.5", "--step", "0.25"]) == 0
    capsys.readouterr()
    out = tmp_path / "small" / "dataset.yaml" / "x.json"
    code, err = _main(["calibrate", tmp_path / "small" / "dataset.yaml", "--json", out], capsys)
    assert code == 2 and err.startswith(f"metrostand calibrate: argument --json: {out}: {out.parent} is a file, not a folder"), err


@pytest.mark.parametrize("value", ["-5", "nan", "0", "inf"])
def test_imu_import_refuses_a_sample_rate_that_is_not_positive_and_finite(value, tmp_path, capsys):
    (tmp_path / "s.csv").write_text("acc_x,acc_y,acc_z,gyr_x,gyr_y,gyr_z,part\n0,0,9.81,0,0,0,x_p\n")
    code, err = _main(["imu", "import", tmp_path / "s.csv", "--sample-rate-hz", value, "--out", tmp_path / "imu"], capsys)
    assert code == 2 and f"argument --sample-rate-hz: expected a finite number > 0, got '{value}'" in err, err
    assert not (tmp_path / "imu").exists()


def test_imu_calibrate_refuses_an_unknown_fixed_parameter(tmp_path, capsys):
    ds = tmp_path / "imu"
    assert cli.main(["imu", "simulate", str(ds), "--design", "faces6", "--static-s", "2", "--rate-hz", "50"]) == 0
    capsys.readouterr()
    code, err = _main(["calibrate", ds / "dataset.yaml", "--json", tmp_path / "c.json", "--fixed", "acc.s_q"], capsys)
    assert code == 2 and "--fixed acc.s_q: the model has no such parameter (known: acc.s_x, acc.s_y, acc.s_z," in err, err
    assert not (tmp_path / "c.json").exists()


def test_an_imu_data_set_with_a_non_finite_sample_rate_is_refused_at_its_descriptor(tmp_path, capsys):
    ds = tmp_path / "imu"
    assert cli.main(["imu", "simulate", str(ds), "--design", "faces6", "--static-s", "2", "--rate-hz", "50"]) == 0
    capsys.readouterr()
    desc = ds / "dataset.yaml"
    text = desc.read_text()
    assert "  sample_rate_hz: 50.0\n" in text
    desc.write_text(text.replace("  sample_rate_hz: 50.0\n", "  sample_rate_hz: .nan\n"))
    line = text[:text.index("sample_rate_hz")].count("\n") + 1
    code, err = _main(["calibrate", desc, "--json", tmp_path / "c.json"], capsys)
    assert code == 2 and err == f"metrostand calibrate: {desc}:{line}:19: sensor.sample_rate_hz: nan is not a finite number — write a " \
                                "finite value (no .nan, .inf)\n", err
