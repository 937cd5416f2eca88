"""The archive on a real PostgreSQL server the test starts and stops itself (Debian's server binaries):
migrations on open, add, list, verify of a tampered log, history, and the schema the models declare."""
from __future__ import annotations

import re
import shutil
from pathlib import Path

import pytest

from archive_support import SERIAL, STAND, calibration_runs, postgresql_server, schema_differences
from metrostand import cli


@pytest.fixture(scope="module")
def pg_url():
    try:
        server = postgresql_server()
        url = server.__enter__()
    except RuntimeError as exc:
        pytest.skip(f"no PostgreSQL server could be started: {exc}")
    yield url
    server.__exit__(None, None, None)


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> list[Path]:
    return calibration_runs(tmp_path_factory.mktemp("pg"), [7] * 5, change_from=2)


def test_add_verify_and_history_on_postgresql(pg_url, logs, tmp_path, capsys):
    copies = [shutil.copy(p, tmp_path / p.name) for p in logs]
    assert cli.main(["archive", "add", *map(str, copies), "--db", pg_url]) == 0, capsys.readouterr().err
    out = capsys.readouterr().out
    assert out.count("calibration #") == 5
    assert cli.main(["archive", "list", "--db", pg_url]) == 0
    out = capsys.readouterr().out
    assert out.startswith("archive postgresql+psycopg://metrostand@127.0.0.1:") and out.count("\nrun #") == 5

    assert cli.main(["history", SERIAL, "--db", pg_url]) == 3
    flags = [line for line in capsys.readouterr().out.splitlines() if line.startswith("FLAG ")]
    assert len(flags) == 1 and flags[0].startswith("FLAG f[1]: calibration #3 changed by +0.05"), flags

    data = bytearray(Path(copies[4]).read_bytes())
    data[-100] ^= 0x40
    Path(copies[4]).write_bytes(bytes(data))
    assert cli.main(["archive", "verify", "--db", pg_url]) == 3
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith(f"CHANGED run #5: {Path(copies[4]).resolve()}") and out[-1] == "5 files checked: 4 unchanged, 1 changed or vanished"


def test_a_certificate_pdf_given_before_its_log_is_filed_under_it_on_postgresql(pg_url, logs, tmp_path, capsys):
    log = Path(shutil.copy(logs[3], tmp_path / "cert_run.mcap"))
    budget, lab = tmp_path / "budget.json", tmp_path / "lab.yaml"
    assert cli.main(["budget", str(log), "--stand", str(STAND), "--json", str(budget)]) == 0
    lab.write_text("lab: {name: Lab, address: Road 1}\n")
    assert cli.main(["certificate", str(budget), "--lab", str(lab), "--out", str(tmp_path / "CERT"), "--accept-untraceable"]) == 0
    capsys.readouterr()
    pdf = tmp_path / "CERT" / "certificate.pdf"
    assert cli.main(["archive", "add", str(pdf), str(log), "--db", pg_url]) == 0, capsys.readouterr().err
    lines = capsys.readouterr().out.splitlines()
    # registered first, though given last (a copy of the run test_add_verify_and_history_on_postgresql registered
    # from logs[3] when that ran first on this server: one run whatever its path)
    run = re.match(rf"{re.escape(str(log))}: (?:run|a copy of run) #(\d+)", lines[0])
    assert run, lines
    assert re.fullmatch(rf"{re.escape(str(pdf))}: certificate #\d+ of run #{run[1]}, calibration #\d+", lines[-1]), lines


def test_models_and_migrations_agree_on_postgresql(pg_url):
    assert schema_differences(pg_url) == ([], "0005")


def test_an_unreachable_server_is_one_line(pg_url, capsys):
    port = int(pg_url.rsplit(":", 1)[1].split("/")[0])
    url = pg_url.replace(f":{port}/", f":{port + 1 if port < 65535 else port - 1}/")
    assert cli.main(["archive", "list", "--db", url]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("metrostand archive list: cannot open the archive postgresql+psycopg://"), err
    assert "that its server runs" in err[0]
