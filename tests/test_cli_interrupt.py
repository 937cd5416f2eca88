"""Ctrl-C stops the foreground servers (``metrostand archive serve``, ``metrostand emulate``) cleanly: status 0, no
traceback, as README's exit table has it. Each runs as the installed command in its own process and gets a real SIGINT
once it has printed its address."""
from __future__ import annotations

import signal
import subprocess
import sys
import urllib.request
from pathlib import Path

import pytest

from metrostand import cli

RUN_LOG = Path(__file__).resolve().parent / "engine_files" / "runs" / "paper3_small.mcap"


def _command() -> list[str]:
    script = Path(sys.executable).with_name("metrostand")
    return [str(script)] if script.exists() else [sys.executable, "-m", "metrostand.cli"]


def _interrupt(argv: list[str]) -> tuple[str, int, str]:
    """Start ``metrostand ARGV``, wait for its first line, send SIGINT: (first line, exit status, stderr)."""
    proc = subprocess.Popen(_command() + argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True)
    try:
        line = proc.stdout.readline()
        assert "Ctrl-C to stop" in line, line + proc.stderr.read()
        if argv[0] == "archive":  # it answers before it is stopped
            with urllib.request.urlopen(line.split(" at ")[1].split()[0], timeout=60) as r:
                assert r.status == 200
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return line, proc.returncode, err


@pytest.mark.parametrize("argv", [["archive", "serve", "--port", "0"], ["emulate", "scpi_turntable", "--listen", "127.0.0.1:0"],
                                  ["emulate", "modbus_turntable", "--listen", "127.0.0.1:0"]], ids=lambda a: " ".join(a[:2]))
def test_ctrl_c_stops_a_foreground_server_with_status_0(argv, tmp_path, capsys):
    if argv[0] == "archive":
        db = tmp_path / "a.sqlite"
        assert cli.main(["archive", "add", str(RUN_LOG), "--db", str(db)]) == 0  # a run and its calibration to serve
        capsys.readouterr()
        argv = argv + ["--db", str(db)]
    line, code, err = _interrupt(argv)
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    assert code == 0 and err == "", (code, err)
