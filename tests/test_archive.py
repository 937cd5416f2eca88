"""The lab archive on SQLite (issue 13): register runs, calibrations and certificates; verify hashes; a sensor's
history flags the injected change; ``run --archive`` registers as it runs; models and migrations agree.

The runs are real small calibrations on the simulated paper stand (75 points, 5 frames a point)."""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from archive_support import PROCEDURE, SERIAL, SMALL, STAND, calibration_runs, schema_differences
from metrostand import cli
from metrostand.hooks import RunOption, hookimpl


@pytest.fixture(scope="module")
def same_noise(tmp_path_factory) -> list[Path]:
    """Five calibrations of one sensor with the same noise draws (seed 5 each time); FOV 1's focal length
    changed from the fourth on: every difference between them is the injected change."""
    return calibration_runs(tmp_path_factory.mktemp("same"), [5] * 5, change_from=3)


@pytest.fixture(scope="module")
def fresh_noise(tmp_path_factory) -> list[Path]:
    """Five calibrations with independent noise (seeds 21..25), the same change from the fourth on."""
    return calibration_runs(tmp_path_factory.mktemp("fresh"), [21, 22, 23, 24, 25], change_from=3)


def _main(capsys, *argv) -> tuple[int, str, str]:
    code = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def _flags(out: str) -> list[str]:
    return [line for line in out.splitlines() if line.startswith("FLAG ")]


def test_add_list_and_verify_report_a_tampered_and_a_vanished_log(same_noise, tmp_path, capsys):
    logs = [shutil.copy(p, tmp_path / p.name) for p in same_noise[:3]]
    db = tmp_path / "archive.sqlite"
    code, out, err = _main(capsys, "archive", "add", *logs, "--db", db)
    assert code == 0, err
    assert out.count("calibration #") == 3 and f"sensor star_sensor {SERIAL}" in out
    code, out, _ = _main(capsys, "archive", "list", "--db", db)
    assert code == 0 and out.count("\nrun #") == 3 and out.count("\ncalibration #") == 3
    assert f"sensor star_sensor {SERIAL} (metrostand sim-multifov-star-sensor): 3 runs, 3 calibrations" in out
    assert _main(capsys, "archive", "verify", "--db", db)[:2] == (0, "3 files checked: 3 unchanged, 0 changed or vanished\n")

    data = bytearray(Path(logs[1]).read_bytes())
    data[len(data) // 2] ^= 0x01  # one bit flipped in the middle of the log
    Path(logs[1]).write_bytes(bytes(data))
    Path(logs[2]).unlink()
    code, out, _ = _main(capsys, "archive", "verify", "--db", db)
    assert code == 3
    problems = out.splitlines()[:-1]
    assert len(problems) == 2 and problems[0].startswith(f"CHANGED run #2: {Path(logs[1]).resolve()} (SHA-256 registered ")
    assert problems[1] == f"VANISHED run #3: {Path(logs[2]).resolve()}"
    assert out.splitlines()[-1] == "3 files checked: 1 unchanged, 2 changed or vanished"
    # registering the changed log again is refused: the archive keeps what it was
    code, _, err = _main(capsys, "archive", "add", logs[1], "--db", db)
    assert code == 2 and "changed since it was registered as run #2" in err


LAB = "lab: {name: Example Metrology Lab, address: \"1 Test Road, Testville\"}\n"


def test_a_certificate_pdf_is_filed_under_the_run_it_names_and_one_add_registers_the_log_first(same_noise, tmp_path, capsys):
    log = Path(shutil.copy(same_noise[0], tmp_path / "run.mcap"))
    budget, lab, cert = tmp_path / "budget.json", tmp_path / "lab.yaml", tmp_path / "CERT"  # CERT: not run/'s results folder
    assert cli.main(["budget", str(log), "--stand", str(STAND), "--json", str(budget)]) == 0
    lab.write_text(LAB)
    assert cli.main(["certificate", str(budget), "--lab", str(lab), "--out", str(cert), "--accept-untraceable"]) == 0
    capsys.readouterr()
    # the certificates before their run log on the command line, into a new archive: the log is registered first
    db = tmp_path / "one.sqlite"
    code, out, err = _main(capsys, "archive", "add", cert / "certificate.pdf", cert / "certificate.html", log, "--db", db)
    assert code == 0, err
    assert f"{cert / 'certificate.pdf'}: certificate #1 of run #1, calibration #1" in out.splitlines()
    assert f"{cert / 'certificate.html'}: certificate #2 of run #1, calibration #1" in out.splitlines()
    # the PDF alone, its run registered before
    db = tmp_path / "two.sqlite"
    assert _main(capsys, "archive", "add", log, "--db", db)[0] == 0
    code, out, err = _main(capsys, "archive", "add", cert / "certificate.pdf", "--db", db)
    assert (code, out) == (0, f"{cert / 'certificate.pdf'}: certificate #1 of run #1, calibration #1\n"), err
    # its run not registered: refused, saying which run log it names
    code, _, err = _main(capsys, "archive", "add", cert / "certificate.pdf", "--db", tmp_path / "three.sqlite")
    digest = json.loads(budget.read_text())["data"]["sha256"]
    assert code == 2 and f"certifies the run log with SHA-256 {digest[:12]}…, which is not registered — register" in err


def test_a_copied_run_log_is_one_run_under_two_paths(same_noise, tmp_path, capsys):
    """A run is its SHA-256: the same log under a second path is a copy of the registered run, not a second run; a
    certificate quoting that SHA-256 and one in the copy's results folder are both the run's (and its calibration's);
    the sensor has one run and one calibration; verify checks both paths."""
    a = Path(shutil.copy(same_noise[0], tmp_path / "a.mcap"))
    b = Path(shutil.copy(a, tmp_path / "b.mcap"))
    budget, lab, cert = tmp_path / "budget.json", tmp_path / "lab.yaml", tmp_path / "CERT"
    assert cli.main(["budget", str(a), "--stand", str(STAND), "--json", str(budget)]) == 0
    lab.write_text(LAB)
    assert cli.main(["certificate", str(budget), "--lab", str(lab), "--out", str(cert), "--accept-untraceable"]) == 0
    (tmp_path / "b").mkdir()  # b.mcap's results folder
    in_b = Path(shutil.copy(cert / "certificate.html", tmp_path / "b" / "certificate.html"))
    digest = json.loads(budget.read_text())["data"]["sha256"]
    capsys.readouterr()
    db = tmp_path / "copies.sqlite"
    code, out, err = _main(capsys, "archive", "add", a, b, cert / "certificate.pdf", in_b, "--db", db)
    assert code == 0, err
    lines = out.splitlines()
    assert lines[0].startswith(f"{a}: run #1 (completed, 75 points") and lines[1].startswith(f"{a.resolve()}#/analysis/")
    assert lines[2:] == [f"{b}: a copy of run #1 (the same SHA-256 {digest[:12]}… as {a.resolve()}): one run, 2 paths",
                         f"{cert / 'certificate.pdf'}: certificate #1 of run #1, calibration #1",
                         f"{in_b}: certificate #2 of run #1, calibration #1"]
    assert _main(capsys, "archive", "add", b, "--db", db)[1] == f"{b}: already registered as a copy of run #1\n"
    code, out, _ = _main(capsys, "archive", "list", "--db", db)
    runs = [line for line in out.splitlines() if line.startswith("run #")]
    assert code == 0 and len(runs) == 1 and runs[0].endswith(f": {a.resolve()}; copy {b.resolve()}")
    assert f"sensor star_sensor {SERIAL} (metrostand sim-multifov-star-sensor): 1 run, 1 calibration" in out
    assert out.count(" of run #1: ") == 2
    assert _main(capsys, "history", SERIAL, "--db", db)[1].startswith(f"star_sensor {SERIAL}: 1 calibration #1 ")
    assert _main(capsys, "archive", "verify", "--db", db)[:2] == (0, "4 files checked: 4 unchanged, 0 changed or vanished\n")

    a.unlink()  # the run's first path gone, its copy kept
    code, out, _ = _main(capsys, "archive", "verify", "--db", db)
    assert (code, out) == (3, f"VANISHED run #1: {a.resolve()}\n4 files checked: 3 unchanged, 1 changed or vanished\n")
    data = bytearray(b.read_bytes())
    data[len(data) // 2] ^= 0x01
    b.write_bytes(bytes(data))
    code, _, err = _main(capsys, "archive", "add", b, "--db", db)
    assert code == 2 and "changed since it was registered as a copy of run #1" in err


def test_a_copy_under_another_serial_is_refused_naming_both(same_noise, tmp_path, capsys):
    """A copy of a run log is the same run of the same unit: ``--serial`` naming another unit than the one its run is
    filed under (as its log records) is refused in one line naming both serials, and nothing is registered; it
    was taken, the copy kept under the original's sensor, the serial given silently dropped. The log itself
    given again under another serial is refused the same way."""
    a = Path(shutil.copy(same_noise[0], tmp_path / "a.mcap"))
    b = Path(shutil.copy(a, tmp_path / "b.mcap"))
    db = tmp_path / "a.sqlite"
    assert _main(capsys, "archive", "add", a, "--db", db)[0] == 0
    for log in (b, a):
        code, out, err = _main(capsys, "archive", "add", log, "--serial", "OTHER-7", "--db", db)
        assert (code, out) == (2, "") and err.splitlines() == [
            f"metrostand archive add: {log}: --serial OTHER-7 contradicts run #1, whose log this is: it is of star_sensor "
            f"{SERIAL} — give --serial {SERIAL} or none: a copy of a run log is the same run, of the same unit"], err
    code, out, _ = _main(capsys, "archive", "list", "--db", db)
    assert code == 0 and "; copy " not in out and "OTHER-7" not in out
    assert _main(capsys, "archive", "add", b, "--serial", SERIAL, "--db", db)[1].startswith(f"{b}: a copy of run #1 ")
    assert _main(capsys, "archive", "add", b, "--serial", "OTHER-7", "--db", db)[0] == 2  # registered as a copy: the same


def test_a_missing_sqlite_archive_is_refused_by_the_read_commands_and_not_created(tmp_path, capsys):
    db = tmp_path / "typo.sqlite"
    for argv in (["archive", "list"], ["archive", "verify"], ["history", SERIAL]):
        code, out, err = _main(capsys, *argv, "--db", db)
        assert (code, out) == (2, ""), err
        assert f"{db}: no archive at this path — create it with `metrostand archive add" in err
        assert not db.exists()


def test_a_calibration_file_is_the_calibration_of_its_run(same_noise, tmp_path, capsys):
    """calibration.json in the run's results folder: one calibration, filed under the run and its sensor."""
    db = tmp_path / "a.sqlite"
    result = same_noise[0].parent / same_noise[0].stem / "calibration.json"
    code, out, err = _main(capsys, "archive", "add", result, "--db", db)
    assert code == 0, err
    assert f"{same_noise[0]}: run #1 (completed, 75 points" in out
    assert out.splitlines()[-1] == f"{result.resolve()}: already registered as calibration #1"
    # a copy without its run: filed under the serial given, and the same document is the same calibration
    loose = tmp_path / "loose.json"
    doc = json.loads(result.read_text())
    doc["metrics"]["note"] = "edited"
    loose.write_text(json.dumps(doc))
    code, _, err = _main(capsys, "archive", "add", loose, "--db", db)
    assert code == 2 and "no sensor to file it under" in err and "--serial" in err
    code, out, err = _main(capsys, "archive", "add", loose, "--db", db, "--serial", "OTHER-7")
    assert code == 0, err
    assert f"calibration #2 of star_sensor OTHER-7, {out.split(', ')[-1].split()[0]} quantities" in out
    assert _main(capsys, "archive", "add", result, "--db", db)[1].endswith("already registered as calibration #1\n")


def test_history_flags_exactly_the_injected_change(same_noise, tmp_path, capsys):
    db = tmp_path / "h.sqlite"
    assert _main(capsys, "archive", "add", *same_noise, "--db", db)[0] == 0
    code, out, err = _main(capsys, "history", SERIAL, "--db", db, "--plot", tmp_path / "plots")
    assert code == 3, err  # a flagged change is a suspect result
    assert out.splitlines()[0].startswith(f"star_sensor {SERIAL}: 5 calibrations #1 ")
    flags = _flags(out)
    assert len(flags) == 1 and flags[0].startswith("FLAG f[1]: calibration #4 changed by +0.05"), flags
    z = float(flags[0].split(" = ")[1].split()[0])
    assert z > 10
    plots = sorted((tmp_path / "plots").glob("*.png"))
    parameters = [line.split()[0] for line in out.splitlines() if line.startswith("  ")]
    assert len(parameters) > 30 and [p.stem for p in plots] == sorted(parameters)
    assert all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in plots)
    assert _main(capsys, "history", SERIAL, "--db", db, "--type", "star_sensor")[0] == 3  # its type: the same history
    assert _main(capsys, "history", SERIAL, "--db", db, "--type", "bogus") == (
        2, "", f"metrostand history: --type bogus: no sensor of that type with serial '{SERIAL}' in the archive (its types: "
               "star_sensor) — give --type one of those, or leave it out\n")


def test_history_with_independent_noise(fresh_noise, tmp_path, capsys):
    """Fresh noise each time: the injected change is flagged where it happened, once; the unchanged parameters'
    changes scatter like normal errors in units of u (k = 2 flags about 4.6 % of them by chance)."""
    db = tmp_path / "f.sqlite"
    assert _main(capsys, "archive", "add", *fresh_noise, "--db", db)[0] == 0
    code, out, _ = _main(capsys, "history", SERIAL, "--db", db)
    flags = _flags(out)
    f1 = [f for f in flags if f.startswith("FLAG f[1]:")]
    assert code == 3 and len(f1) == 1 and "calibration #4" in f1[0], flags
    from metrostand.plugins.archive.db import open_archive
    from metrostand.plugins.archive.history import find_sensor, history

    archive = open_archive(str(db))
    with archive.session() as s:
        h = history(s, find_sensor(s, SERIAL))
    archive.close()
    zs = [e.z for p, entries in h.parameters.items() if p != "f[1]" for e in entries if e.z is not None]
    others = [f for f in flags if not f.startswith("FLAG f[1]:")]
    print(f1[0])
    print(f"{len(zs)} unchanged comparisons: rms z {(sum(z * z for z in zs) / len(zs)) ** 0.5:.2f}, "
          f"{len(others)} flagged by chance ({100 * len(others) / len(zs):.1f} %)")
    assert len(zs) > 100
    assert 0.6 < (sum(z * z for z in zs) / len(zs)) ** 0.5 < 1.5  # u describes the scatter of repeated calibrations
    assert len(others) <= 0.15 * len(zs)


def _after_registrations(monkeypatch, observe):
    """``observe(log)`` after each of ``run --archive``'s registrations (its RunOption's started and finished), in a list."""
    from metrostand.plugins.archive.live import RUN_OPTION

    seen = []
    for hook in ("started", "finished"):
        def spy(archive, log, real=getattr(RUN_OPTION, hook)):
            real(archive, log)
            seen.append(observe(log))
        monkeypatch.setattr(RUN_OPTION, hook, spy)
    return seen


def test_run_with_archive_registers_it_as_it_runs(tmp_path, capsys, monkeypatch):
    """Registered at its start and brought up to date at its end, the archive opened (and migrated) once for both."""
    from alembic import command

    monkeypatch.chdir(tmp_path)
    db, migrations, upgrade = tmp_path / "lab.sqlite", [], command.upgrade
    seen = _after_registrations(monkeypatch, lambda log: _status_in(db, log))  # what the archive holds right after each
    monkeypatch.setattr(command, "upgrade", lambda config, revision: (migrations.append(revision), upgrade(config, revision)))
    argv = ["run", PROCEDURE, "--stand", STAND, "--out", tmp_path / "r.mcap", "--seed", "3", "--archive", db, "--no-progress"]
    argv += [a for k, v in SMALL.items() for a in ("--set", f"{k}={v}")]
    code, out, err = _main(capsys, *argv)
    assert code == 0, err
    assert seen == [("running", 0), ("completed", 75)]  # registered at its start, brought up to date at its end
    assert len(migrations) == 1  # before, the run opened the archive three times (check, start, end)
    code, out, _ = _main(capsys, "archive", "list", "--db", db)
    assert "completed, verdict pass 75 points, multi_fov_calibration on sim_paper_3fov" in out and out.count("\ncalibration #1 ") == 1
    assert _main(capsys, "archive", "verify", "--db", db)[0] == 0


def _serial_less_emu_stand(folder: Path) -> Path:
    """emu_serial.yaml with its emulated telemetry sensor reporting no serial (``emulator: {serial: ""}``)."""
    import yaml
    from emulated_grid import STANDS

    stand = yaml.safe_load((STANDS / "emu_serial.yaml").read_text())
    stand["devices"]["sensor"]["settings"]["emulator"]["serial"] = ""
    path = folder / "emu_serial_no_serial.yaml"
    path.write_text(yaml.safe_dump(stand, sort_keys=False))
    return path


def test_run_serial_files_the_running_run_of_a_sensor_without_one(tmp_path, capsys, monkeypatch):
    """An emulated telemetry sensor that reports no serial: ``run --serial`` names the unit from the start, so
    the run is filed under it while it runs (before, the start's registration asked for the --serial it was given)."""
    from emulated_grid import GRID

    db = tmp_path / "lab.sqlite"
    seen = _after_registrations(monkeypatch, lambda log: _sensor_of(db, log))
    (tmp_path / "grid.yaml").write_text(GRID)
    stand = _serial_less_emu_stand(tmp_path)
    code, _, err = _main(capsys, "run", tmp_path / "grid.yaml", "--stand", stand, "--out", tmp_path / "r.mcap",
                         "--serial", "TS-7", "--archive", db, "--no-progress")
    assert code == 0, err
    assert seen == [("running", "star_sensor", "TS-7"), ("completed", "star_sensor", "TS-7")]


def test_an_aborted_run_whose_archive_step_fails_reports_both_and_exits_as_aborted(tmp_path):
    """Ctrl-C (SIGINT, no terminal: abort) during a run on the emulated stand whose archive became unreadable
    meanwhile: the abort line, then the archive's failure, and the abort's status 3."""
    import signal
    import subprocess
    import sys
    import time

    from emulated_grid import GRID

    from metrostand.errors import UserError
    from metrostand.runlog import RunLogReader

    (tmp_path / "grid.yaml").write_text(GRID.replace("half_width_deg: 0.5", "half_width_deg: 5.0"))  # 441 points
    stand = _serial_less_emu_stand(tmp_path)
    db, log = tmp_path / "lab.sqlite", tmp_path / "r.mcap"
    proc = subprocess.Popen([sys.executable, "-m", "metrostand.cli", "run", str(tmp_path / "grid.yaml"), "--stand",
                             str(stand), "--out", str(log), "--serial", "TS-7", "--archive", str(db), "--no-progress"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    def past_first_point() -> bool:  # registered, and its runner past its first point (the log is being written)
        try:
            return bool(RunLogReader(log).points())
        except UserError:  # not there yet, empty, or no header yet
            return False

    try:
        while not past_first_point():
            assert proc.poll() is None, proc.communicate()
            time.sleep(0.05)
        db.write_bytes(b"not a database\n" * 64)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=120)
    finally:
        proc.kill()
    lines = err.strip().splitlines()
    assert proc.returncode == 3 and len(lines) == 2, err
    assert lines[0].startswith("aborted: interrupted at step steps[2].grid, point ") and "teardown done" in lines[0]
    assert lines[1].startswith(f"metrostand run: cannot open the archive sqlite:///{db}: file is not a database"), lines


def test_a_run_failing_with_a_user_error_whose_archive_step_fails_reports_the_run_error_first(tmp_path, capsys):
    """A run on the simulated stand that ends with an expected error of its own (its report's path is a folder:
    status 2) and whose archive became unreadable meanwhile (the calibration's JSON was written over the SQLite
    file): the run's error, then the archive's failure, and the run's status 2 (before, the archive's line came first)."""
    db, log = tmp_path / "lab.sqlite", tmp_path / "r.mcap"
    (tmp_path / "r" / "report.md").mkdir(parents=True)
    argv = ["run", PROCEDURE, "--stand", STAND, "--out", log, "--seed", "3", "--archive", db, "--no-progress",
            "--set", f"result={db}"] + [a for k, v in SMALL.items() for a in ("--set", f"{k}={v}")]
    code, _, err = _main(capsys, *argv)
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 2, err
    assert lines[0] == f"metrostand run: {tmp_path / 'r' / 'report.md'}: is a folder, expected a file — check the path", lines
    assert lines[1].startswith(f"metrostand run: cannot open the archive sqlite:///{db}: file is not a database"), lines
    assert json.loads(db.read_text())["format"]  # the archive file holds the calibration: what made its step fail


class _Probe:
    """A second run option, ``--probe VALUE``, registered through the plugin manager as a plugin's would be: its
    ``open`` refuses ``bad``; its ``close`` fails for a state opened from ``sticky``."""

    @staticmethod
    @hookimpl
    def metrostand_run_options():
        from metrostand.errors import UserError

        def open_probe(value):
            if value == "bad":
                raise UserError("--probe bad: refused", hint="give good or sticky")
            return value

        def close_probe(state):
            if state == "sticky":
                raise UserError("--probe sticky: cannot let go", hint="nothing to do")

        return [RunOption("probe", "a test's run option", "VALUE", open_probe, lambda s, log: None, lambda s, log: None,
                          close_probe)]


def _with_probe(monkeypatch) -> list:
    """Make ``--probe`` a run option after ``--archive``; the engines the archive's ``close`` disposes (SQLAlchemy's
    engine_disposed event of the engine it opened), one entry per disposal."""
    from sqlalchemy import event

    import metrostand.registry as registry_mod
    from metrostand.plugins.archive.live import RUN_OPTION
    from metrostand.registry import Registry

    reg = Registry(extra_plugins=[_Probe])
    assert list(reg.all("run_options")) == ["archive", "probe"]  # opened in this order
    monkeypatch.setattr(registry_mod, "default_registry", lambda: reg)
    disposed = []

    def spy(value, real=RUN_OPTION.open):
        archive = real(value)
        event.listen(archive.engine, "engine_disposed", disposed.append)
        return archive

    monkeypatch.setattr(RUN_OPTION, "open", spy)
    return disposed


def test_a_run_option_that_fails_to_open_closes_the_archive_opened_before_it(tmp_path, capsys, monkeypatch):
    """``--archive`` opened, then ``--probe`` refusing its value: the archive is closed (its engine disposed) before the
    refusal reaches the user as the command's one line (status 2); nothing ran (before, the archive stayed open)."""
    disposed = _with_probe(monkeypatch)
    code, _, err = _main(capsys, "run", PROCEDURE, "--stand", STAND, "--out", tmp_path / "r.mcap", "--archive",
                         tmp_path / "lab.sqlite", "--probe", "bad", "--no-progress")
    assert (code, err) == (2, "metrostand run: --probe bad: refused — give good or sticky\n")
    assert len(disposed) == 1 and not (tmp_path / "r.mcap").exists()


def test_every_run_option_is_closed_when_one_close_fails_and_the_first_error_wins(tmp_path, capsys, monkeypatch):
    """A run that fails (no such procedure) with ``--probe`` whose ``close`` fails, closed before the archive (the last
    opened first): the run's error, then the probe's as a note; the archive closed all the same (before, the probe's
    error replaced the run's)."""
    disposed = _with_probe(monkeypatch)
    proc = tmp_path / "nosuch.yaml"
    code, _, err = _main(capsys, "run", proc, "--stand", STAND, "--out", tmp_path / "r.mcap", "--archive",
                         tmp_path / "lab.sqlite", "--probe", "sticky", "--no-progress")
    lines = err.splitlines()
    assert code == 2 and len(lines) == 2, err
    assert lines[0].startswith(f"metrostand run: {proc}: ") and "no such file" in lines[0], lines
    assert lines[1] == "metrostand run: --probe sticky: cannot let go — nothing to do"
    assert len(disposed) == 1


def _sensor_of(url, log):
    from metrostand.plugins.archive.db import open_archive
    from metrostand.plugins.archive.models import Run

    archive = open_archive(str(url), read_only=True)
    with archive.session() as s:
        row = s.query(Run).filter_by(log_path=str(Path(log).resolve())).one()
        out = (row.status, row.sensor.type, row.sensor.serial)
    archive.close()
    return out


def _status_in(url, log):
    from metrostand.plugins.archive.db import open_archive
    from metrostand.plugins.archive.models import Run

    archive = open_archive(str(url), read_only=True)
    with archive.session() as s:
        row = s.query(Run).filter_by(log_path=str(Path(log).resolve())).one_or_none()
        out = (row.status, row.points) if row else None
    archive.close()
    return out


def test_models_and_migrations_agree(tmp_path):
    """The shipped migrations build exactly the schema the models declare (alembic's autogenerate finds nothing)."""
    assert schema_differences(str(tmp_path / "m.sqlite")) == ([], "0005")


def test_an_imu_calibration_is_filed_under_the_serial_given(tmp_path, capsys):
    """imu-calibration/1 from `metrostand calibrate` on a simulated IMU data set (no run log: --serial names the item)."""
    assert cli.main(["imu", "simulate", str(tmp_path / "imu"), "--seed", "4"]) == 0
    assert cli.main(["calibrate", str(tmp_path / "imu" / "dataset.yaml"), "--json", str(tmp_path / "imu.json")]) == 0
    capsys.readouterr()
    db = tmp_path / "i.sqlite"
    code, out, err = _main(capsys, "archive", "add", tmp_path / "imu.json", "--db", db, "--serial", "IMU-42")
    assert code == 0, err
    doc = json.loads((tmp_path / "imu.json").read_text())
    free = [k for k, v in doc["parameters"].items() if not v["fixed"]]
    assert out.strip().endswith(f"calibration #1 of imu IMU-42, {len(free)} quantities") and len(free) >= 24
    code, out, _ = _main(capsys, "history", "IMU-42", "--db", db)
    assert code == 0 and out.startswith("imu IMU-42: 1 calibration #1 ")
    k = free[0]
    assert f"  {k} [{doc['parameters'][k]['unit']}]: {doc['parameters'][k]['value']:.9g} ± {doc['parameters'][k]['sigma']:.3g} (u from sigma), first" in out


def test_a_budget_gives_its_calibration_the_combined_and_expanded_uncertainties(same_noise, tmp_path, capsys):
    """`metrostand budget` of a run (the stand's Type B inputs): registered beside the run's calibration, it replaces
    the fit's σ by the budget's u_c, with U and k, for each measurand; its run's verdict is registered too."""
    log = Path(shutil.copy(same_noise[0], tmp_path / "b.mcap"))
    budget = tmp_path / "b" / "budget.json"
    assert cli.main(["budget", str(log), "--stand", str(STAND), "--json", str(budget)]) == 0
    capsys.readouterr()
    doc = json.loads(budget.read_text())
    db = tmp_path / "b.sqlite"
    code, out, err = _main(capsys, "archive", "add", log, budget, "--db", db)
    assert code == 0, err
    n = len(doc["measurands"])
    assert out.splitlines()[-1] == f"{budget}: budget of calibration #1: u from the budget for {n} of 38 quantities"
    assert _main(capsys, "archive", "add", budget, "--db", db)[1].splitlines()[-1] == f"{budget}: already registered as the budget of calibration #1"

    from metrostand.plugins.archive.db import open_archive
    from metrostand.plugins.archive.models import Calibration, Run

    archive = open_archive(str(db))
    with archive.session() as s:
        results = {r.parameter: r for r in s.get(Calibration, 1).results}
        verdicts = [(v.name, v.outcome) for v in s.get(Run, 1).verdicts]
    archive.close()
    for m in doc["measurands"]:
        r = results[m["key"]]
        assert (r.u_source, r.u, r.expanded, r.k) == ("budget", m["combined_standard_uncertainty"], m["expanded_uncertainty"],
                                                      m["coverage_factor"])
        assert r.u > r.sigma and r.value == m["value"]
    assert {r.u_source for p, r in results.items() if p not in {m["key"] for m in doc["measurands"]}} == {"sigma"}
    assert verdicts == [("run", "pass")]
    # a budget of another run log is refused
    other = Path(shutil.copy(same_noise[1], tmp_path / "c.mcap"))
    code, _, err = _main(capsys, "archive", "add", budget, "--run", other, "--db", tmp_path / "c.sqlite")
    assert code == 2 and "is the budget of another run log" in err


def test_a_budget_without_its_run_log_files_its_own_calibration_under_the_serial(same_noise, tmp_path, capsys):
    """A budget whose run log is gone (not beside it, its recorded path vanished, no registered run has its SHA-256):
    its calibration result is registered under ``--serial`` with the budget's u, and is that budget's calibration."""
    log = Path(shutil.copy(same_noise[0], tmp_path / "gone.mcap"))
    budget = tmp_path / "budget.json"
    assert cli.main(["budget", str(log), "--stand", str(STAND), "--json", str(budget)]) == 0
    log.unlink()
    capsys.readouterr()
    doc, db = json.loads(budget.read_text()), tmp_path / "l.sqlite"
    code, out, err = _main(capsys, "archive", "add", budget, "--db", db, "--serial", "LOOSE-1")
    assert code == 0, err
    assert out.strip() == f"{budget.resolve()}: calibration #1 of star_sensor LOOSE-1, 38 quantities"
    assert _main(capsys, "archive", "add", budget, "--db", db)[1].strip() == f"{budget.resolve()}: already registered as calibration #1"

    from metrostand.plugins.archive.db import open_archive
    from metrostand.plugins.archive.models import Calibration

    archive = open_archive(str(db))
    with archive.session() as s:
        cal = s.get(Calibration, 1)
        budgeted = {r.parameter: r.u for r in cal.results if r.u_source == "budget"}
        source = (cal.run_id, cal.budget_source, cal.sensor.serial)
    archive.close()
    assert budgeted == {m["key"]: m["combined_standard_uncertainty"] for m in doc["measurands"]}
    assert source == (None, str(budget.resolve()), "LOOSE-1")


def test_an_archive_made_at_the_first_migration_is_brought_forward_on_open(same_noise, tmp_path):
    from alembic import command
    from sqlalchemy import create_engine, text

    from metrostand.plugins.archive.db import alembic_config, open_archive
    from metrostand.plugins.archive.models import Calibration

    db = tmp_path / "old.sqlite"
    engine = create_engine(f"sqlite:///{db}")
    with engine.begin() as conn:
        command.upgrade(alembic_config(conn), "0001")
        conn.execute(text("insert into sensors (type, serial) values ('star_sensor', 'OLD-1')"))
        conn.execute(text("insert into calibrations (sensor_id, format, doc_sha256, source, calibrated_at, registered_at) "
                          "values (1, 'multifov-calibration/1', 'abc', 'x.json', '2020-01-01', '2020-01-01')"))
    engine.dispose()
    archive = open_archive(str(db))
    with archive.session() as s:
        cal = s.get(Calibration, 1)
        assert (cal.sensor.serial, cal.budget_source) == ("OLD-1", None)
        version = s.connection().exec_driver_sql("select version_num from alembic_version").scalar()
    archive.close()
    assert version == "0005" and cal.suspect is None and cal.data_path is None


def test_an_archive_with_a_run_registered_twice_folds_it_into_one_run_on_open(tmp_path):
    """An archive at migration 0002 holding one log (one SHA-256) as two runs, a certificate filed under the second:
    migration 0004 makes the second path a copy of the first run and the certificate that run's."""
    from alembic import command
    from sqlalchemy import create_engine, text

    from metrostand.plugins.archive.db import alembic_config, open_archive
    from metrostand.plugins.archive.models import Certificate, Run

    db = tmp_path / "twice.sqlite"
    engine = create_engine(f"sqlite:///{db}")
    with engine.begin() as conn:
        command.upgrade(alembic_config(conn), "0002")
        for path in ("/lab/a.mcap", "/lab/b.mcap"):
            conn.execute(text("insert into runs (log_path, sha256, status, registered_at) values (:p, 'abc', 'completed', "
                              "'2020-01-01')"), {"p": path})
            conn.execute(text("insert into verdicts (run_id, name, outcome) values ((select max(id) from runs), 'run', 'PASS')"))
        conn.execute(text("insert into runs (log_path, sha256, status, registered_at) values ('/lab/c.mcap', 'abc', 'running', "
                          "'2020-01-01')"))  # a log being written: its SHA-256 is no run's yet
        conn.execute(text("insert into certificates (run_id, path, sha256, media_type, registered_at) "
                          "values (2, '/lab/b/certificate.pdf', 'def', 'application/pdf', '2020-01-01')"))
    engine.dispose()
    archive = open_archive(str(db))
    with archive.session() as s:
        runs = [(r.id, r.log_path, [c.path for c in r.copies], [v.name for v in r.verdicts]) for r in s.query(Run).order_by(Run.id)]
        certificate_run = s.get(Certificate, 1).run_id
    archive.close()
    assert runs == [(1, "/lab/a.mcap", ["/lab/b.mcap"], ["run"]), (3, "/lab/c.mcap", [], [])]
    assert certificate_run == 1


def test_an_imu_run_registers_its_imu_and_calibration(tmp_path, capsys, monkeypatch):
    """The IMU plugin's multi-position procedure on its simulated stand: the unit under test is the IMU its log names."""
    monkeypatch.chdir(tmp_path)
    root = Path(__file__).resolve().parents[1] / "procedures"
    db = tmp_path / "imu.sqlite"
    code, _, err = _main(capsys, "run", root / "imu_multiposition.yaml", "--stand", root / "stands" / "sim_imu.yaml",
                         "--out", tmp_path / "imu.mcap", "--seed", "2", "--archive", db, "--no-progress")
    assert code == 0, err
    code, out, _ = _main(capsys, "archive", "list", "--db", db)
    doc = json.loads((tmp_path / "imu" / "calibration.json").read_text())
    free = sum(not v["fixed"] for v in doc["parameters"].values())
    assert code == 0 and "\nsensor imu SIM-IMU-0001 (metrostand sim-imu): 1 run, 1 calibration" in out
    assert f"imu-calibration/1 of SIM-IMU-0001, {free} quantities" in out
