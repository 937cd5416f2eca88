"""Ctrl-C, SIGTERM and SIGHUP stop the foreground servers (``metrostand archive serve``, ``metrostand emulate``)
cleanly: status 0, no traceback, as README's exit table has it; each runs as the installed command in its own process and
gets the real signal once it has printed its address. A SIGTERM (``kill``, ``timeout``, systemd, a CI cancel) or SIGHUP
to ``metrostand run`` runs the teardown a Ctrl-C runs: checked on an emulator in its own process, asked over its own
connection after the run's process has ended."""
from __future__ import annotations

import signal
import subprocess
import sys
import urllib.request
import json
import socket
from pathlib import Path

import pytest

from metrostand import cli

RUN_LOG = Path(__file__).resolve().parent / "engine_files" / "runs" / "paper3_small.mcap"


def _command() -> list[str]:
    script = Path(sys.executable).with_name("metrostand")
    return [str(script)] if script.exists() else [sys.executable, "-m", "metrostand.cli"]


def _interrupt(argv: list[str], signum: int = signal.SIGINT) -> tuple[str, int, str]:
    """Start ``metrostand ARGV``, wait for its first line, send ``signum``: (first line, exit status, stderr)."""
    proc = subprocess.Popen(_command() + argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True)
    try:
        line = proc.stdout.readline()
        assert "Ctrl-C to stop" in line, line + proc.stderr.read()
        if argv[0] == "archive":  # it answers before it is stopped
            with urllib.request.urlopen(line.split(" at ")[1].split()[0], timeout=60) as r:
                assert r.status == 200
        proc.send_signal(signum)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return line, proc.returncode, err


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP], ids=lambda s: signal.Signals(s).name)
@pytest.mark.parametrize("argv", [["archive", "serve", "--port", "0"], ["emulate", "scpi_turntable", "--listen", "127.0.0.1:0"],
                                  ["emulate", "modbus_turntable", "--listen", "127.0.0.1:0"]], ids=lambda a: " ".join(a[:2]))
def test_a_stop_signal_stops_a_foreground_server_with_status_0(argv, signum, tmp_path, capsys):
    if argv[0] == "archive":
        db = tmp_path / "a.sqlite"
        assert cli.main(["archive", "add", str(RUN_LOG), "--db", str(db)]) == 0  # a run and its calibration to serve
        capsys.readouterr()
        argv = argv + ["--db", str(db)]
    line, code, err = _interrupt(argv, signum)
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    assert code == 0 and err == "", (code, err)


STAND = """name: emu_external
devices:
  turntable:
    kind: turntable
    plugin: scpi
    settings:
      url: {url}
      limits:
        outer: {{min_deg: -90, max_deg: 90, max_rate_deg_s: 20, max_accel_deg_s2: 50}}
        middle: {{min_deg: -90, max_deg: 90, max_rate_deg_s: 20, max_accel_deg_s2: 50}}
        inner: {{min_deg: -360, max_deg: 360, max_rate_deg_s: 30, max_accel_deg_s2: 60}}
      timeout_s: 2.0
safety:
  turntable:
    inner: {{continuous: true}}
"""
LONG_RATE = """name: long_rate
steps:
  - move: {outer: 0, middle: 0, inner: 0}
  - rate: {axes: {inner: 10.0}, duration_s: 600}
"""


class _Controller:
    """A connection of our own to the emulated SCPI controller (it serves several at once)."""

    def __init__(self, url: str):
        host, port = url.removeprefix("socket://").rsplit(":", 1)
        self.sock = socket.create_connection((host, int(port)), timeout=10)
        self.lines = self.sock.makefile("r", encoding="ascii", newline="\n")

    def ask(self, query: str) -> str:
        self.sock.sendall(query.encode("ascii") + b"\n")
        return self.lines.readline().strip()

    def inner_rate(self) -> float:
        return float(self.ask(":read:rate? 3"))


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGHUP], ids=lambda s: signal.Signals(s).name)
def test_a_stop_signal_to_a_run_stops_the_spinning_stage_and_closes_the_run_log(signum, tmp_path):
    from metrostand.plugins.scpi_turntable.emulator import STAT_AT_REST
    from metrostand.runlog import RunLogReader

    emulator = subprocess.Popen(_command() + ["emulate", "scpi_turntable", "--listen", "127.0.0.1:0"], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True)
    run = None
    try:
        banner = emulator.stdout.readline()
        url = banner.split(" at ")[1].split()[0]
        (tmp_path / "stand.yaml").write_text(STAND.format(url=url))
        (tmp_path / "proc.yaml").write_text(LONG_RATE)
        out = tmp_path / "run.mcap"
        run = subprocess.Popen(_command() + ["run", "proc.yaml", "--stand", "stand.yaml", "--out", str(out), "--no-progress"], cwd=tmp_path,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True)
        table = _Controller(url)
        while table.inner_rate() < 9.99 and run.poll() is None:  # the run's rate segment has begun (it lasts 600 s)
            pass
        assert run.poll() is None, run.communicate()
        run.send_signal(signum)
        stdout, stderr = run.communicate(timeout=120)
        assert run.returncode == 3, (run.returncode, stdout, stderr)
        assert stderr.splitlines() == [f"aborted: stopped by {signal.Signals(signum).name} at step steps[1].rate (teardown done: "
                                       "turntable stopped, run log closed)"], stderr
        for _ in range(100_000):  # ramping down from 10 deg/s and settling (0.4 s); never at rest if it was not stopped
            if int(table.ask(":read:stat? 3")) & STAT_AT_REST:
                break
        assert int(table.ask(":read:stat? 3")) & STAT_AT_REST and table.inner_rate() == 0.0
        log = RunLogReader(out)
        assert log.damage() is None  # complete: `recover` is not needed
        events = list(log.iter_topic("/procedure/events"))
        assert [e["event"] for e in events][-2:] == ["abort", "teardown"], events
        assert [json.loads(d)["op"] for t, _, d in log.messages if t == "/stage/turntable/command"][-1] == "stop"
        assert log.verdict()["outcome"] != "pass"
    finally:
        for proc in (run, emulator):
            if proc is not None and proc.poll() is None:
                proc.kill()
                proc.wait()
