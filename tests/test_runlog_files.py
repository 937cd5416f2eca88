"""Run-log files: created exclusively (unique default names, an existing ``--out`` refused), results beside
their own log, resume that says what it does, and damaged or foreign files named as such by every command."""
from __future__ import annotations

import os
import subprocess
import sys
import threading
from pathlib import Path

import pytest

import engine_fakes
from metrostand.errors import UserError
from metrostand.registry import Registry
from metrostand.runlog import RunLog, RunLogReader
from metrostand.session import run_procedure

HERE = Path(__file__).parent
ROOT = HERE.parent
FILES = HERE / "engine_files"
GRID, FAKE = FILES / "small_grid.yaml", FILES / "stand_fake_3fov.yaml"
TRACK, NOSENSOR = FILES / "track_only.yaml", FILES / "stand_sim_nosensor.yaml"
PAPER = FILES / "runs" / "paper3_small.mcap"  # 147 points of the real calibration procedure, 49 per FOV
SETS = {"fovs": [1, 2, 3], "half_width_deg": 0.5, "step_deg": 0.5, "frames": 2}


def ms(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "metrostand.cli", *map(str, args)], capture_output=True, text=True,
                          stdin=subprocess.DEVNULL, cwd=cwd)


def cli(*args: object) -> subprocess.CompletedProcess:
    """``metrostand ARGS`` in this process (fast; an exception escaping ``main`` fails the test as a traceback would)."""
    import contextlib
    import io

    from metrostand.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main([str(a) for a in args])
    return subprocess.CompletedProcess(args, code, out.getvalue(), err.getvalue())


def one_line_error(proc: subprocess.CompletedProcess, command: str) -> str:
    """The single stderr line of a refused command (status 2, no traceback)."""
    assert proc.returncode == 2, (proc.returncode, proc.stdout, proc.stderr)
    assert "Traceback" not in proc.stderr and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert proc.stderr.startswith(f"metrostand {command}: ")
    return proc.stderr.strip()


@pytest.fixture
def reg() -> Registry:
    return Registry(extra_plugins=[engine_fakes])


# -- exclusive creation ------------------------------------------------------------------------------

def test_two_runs_started_in_the_same_second_without_out_both_keep_every_point(reg, tmp_path, monkeypatch):
    """Both runs compute the same default name (the second frozen, as when they start together): the
    second gets ``-2``; each log holds all its points and each result file sits beside its own log."""
    import metrostand.session as session

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(session.time, "strftime", lambda fmt, *a: "20261216-230000")
    results: dict[int, tuple] = {}

    def one(seed: int) -> None:
        results[seed] = run_procedure(GRID, FAKE, registry=reg, sets=SETS, seed=seed, echo=lambda s: None)

    threads = [threading.Thread(target=one, args=(s,)) for s in (1, 2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    paths = {results[s][1] for s in (1, 2)}
    assert {p.name for p in paths} == {"small_grid-20261216-230000.mcap", "small_grid-20261216-230000-2.mcap"}
    for seed in (1, 2):
        result, path = results[seed]
        assert len(result.points) == 27
        log = RunLogReader(tmp_path / path)
        assert not log.truncated and [p.to_json() for p in log.points()] == [p.to_json() for p in result.points]
        assert log.run_info()["seed"] == seed
        assert (tmp_path / path.parent / path.stem / "result.json").read_text().count('"seed": ' + str(seed)) == 1


def test_two_cli_runs_started_at_once_without_out_both_keep_every_point(tmp_path):
    cmd = [sys.executable, "-m", "metrostand.cli", "run", str(TRACK), "--stand", str(NOSENSOR)]
    procs = [subprocess.Popen(cmd, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                              stdin=subprocess.DEVNULL) for _ in range(2)]
    outs = [p.communicate(timeout=120) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], outs
    logs = sorted((tmp_path / "runs").glob("*.mcap"))
    assert len(logs) == 2
    for log in logs:
        assert len(RunLogReader(log).points()) == 3 and not RunLogReader(log).truncated
    assert sorted(o.split("run log: ")[1].split(" (")[0] for o, _ in outs) == sorted(str(p.relative_to(tmp_path)) for p in logs)


def test_an_existing_out_is_refused_and_left_as_it_was(tmp_path):
    out = tmp_path / "run.mcap"
    out.write_bytes(PAPER.read_bytes())
    line = one_line_error(ms("run", TRACK, "--stand", NOSENSOR, "--out", out), "run")
    assert f"{out}: exists already, and a run log is never overwritten — give another --out" in line
    assert out.read_bytes() == PAPER.read_bytes() and sorted(os.listdir(tmp_path)) == ["run.mcap"]


def test_a_unique_name_is_taken_atomically(tmp_path):
    first = RunLog(tmp_path / "a.mcap", unique=True)
    second = RunLog(tmp_path / "a.mcap", unique=True)
    assert (first.path.name, second.path.name) == ("a.mcap", "a-2.mcap")
    with pytest.raises(UserError, match="exists already"):
        RunLog(tmp_path / "a.mcap")
    first.close(), second.close()


# -- resume ------------------------------------------------------------------------------------------

def _prefix(log: Path, points: int, out: Path) -> Path:
    """``out``: the shortest prefix of ``log`` with its run header and ``points`` points (as if killed then)."""
    data = log.read_bytes()

    def enough(size: int) -> bool:  # grows with size: a bisection finds the shortest
        out.write_bytes(data[:size])
        reader = RunLogReader(out)
        return len(reader.points()) >= points and {"stand", "procedure"} <= set(reader.attachments)

    lo, hi = 0, len(data)
    while lo < hi:
        mid = (lo + hi) // 2
        lo, hi = (lo, mid) if enough(mid) else (mid + 1, hi)
    enough(lo)
    assert len(RunLogReader(out).points()) == points and RunLogReader(out).truncated
    return out


def _cut_run(reg, tmp_path: Path, points: int) -> Path:
    """A run log of the small grid that stopped after ``points`` points (its end missing, as if killed)."""
    run_procedure(GRID, FAKE, registry=reg, out=tmp_path / "full.mcap", sets=SETS, seed=11, echo=lambda s: None)
    return _prefix(tmp_path / "full.mcap", points, tmp_path / "cut.mcap")


def test_resume_says_after_which_point_and_refuses_other_seed_or_set(reg, tmp_path, capsys):
    cut = _cut_run(reg, tmp_path, 20)
    before = cut.read_bytes()
    with pytest.raises(UserError, match=r"--seed 12 differs from the seed 11 the run recorded"):
        run_procedure(GRID, FAKE, registry=reg, resume=cut, seed=12)
    with pytest.raises(UserError, match=r"--set frames=3 differs from the value 2 the run recorded"):
        run_procedure(GRID, FAKE, registry=reg, resume=cut, sets=["frames=3"])
    assert cut.read_bytes() == before
    result, path = run_procedure(GRID, FAKE, registry=reg, resume=cut, seed=11, sets=["frames=2"])
    assert "resuming after point 20 of 27\n" in capsys.readouterr().out
    assert path == cut and len(result.points) == 27 and not RunLogReader(cut).truncated
    with pytest.raises(UserError, match="holds all 27 points of its run already: nothing to resume"):
        run_procedure(GRID, FAKE, registry=reg, resume=cut)


def test_resume_into_another_out_leaves_the_original_and_refuses_an_existing_out(reg, tmp_path, capsys):
    cut = _cut_run(reg, tmp_path, 9)
    before = cut.read_bytes()
    with pytest.raises(UserError, match="full.mcap: exists already"):
        run_procedure(GRID, FAKE, registry=reg, resume=cut, out=tmp_path / "full.mcap")
    _, path = run_procedure(GRID, FAKE, registry=reg, resume=cut, out=tmp_path / "next.mcap")
    assert f"resuming after point 9 of 27, into {tmp_path / 'next.mcap'}" in capsys.readouterr().out
    assert cut.read_bytes() == before and len(RunLogReader(path).points()) == 27


@pytest.mark.parametrize("content", [None, b"", os.urandom(4096), b"seed: 1\n"], ids=["missing", "empty", "random", "text"])
def test_resume_of_a_missing_empty_or_foreign_file_is_one_line(tmp_path, content):
    bad = tmp_path / "bad.mcap"
    if content is not None:
        bad.write_bytes(content)
    line = one_line_error((ms if content is None else cli)("run", TRACK, "--stand", NOSENSOR, "--resume", bad), "run")
    expect = {None: "no such file", b"": "is empty (0 bytes)"}.get(content, "is not an MCAP file")
    assert f"{bad}: {expect}" in line


# -- damaged and foreign files on every command that reads a run log ----------------------------------

COMMANDS = {"export": lambda log, tmp: ["export", log, tmp / "ds"],
            "calibrate": lambda log, tmp: ["calibrate", log, "--json", tmp / "cal.json"],
            "diagnose": lambda log, tmp: ["diagnose", log, "--json", tmp / "diag.json"],
            "replay": lambda log, tmp: ["replay", log],
            "recover": lambda log, tmp: ["recover", log, "--out", tmp / "fixed.mcap"]}
OUTPUTS = {"export": "ds", "calibrate": "cal.json", "diagnose": "diag.json", "recover": "fixed.mcap"}


@pytest.mark.parametrize("command", sorted(COMMANDS))
@pytest.mark.parametrize("kind, content, message", [
    ("empty", b"", "is empty (0 bytes), not an MCAP run log"),
    ("six_bytes", b"hello\n", "is not an MCAP file (text without the MCAP magic, 6 bytes)"),
    ("text", b"name: not a run log\nsteps: []\n" * 20, "is not an MCAP file (text without the MCAP magic)"),
    ("random", bytes(range(256)) * 16, "is not an MCAP file (binary data without the MCAP magic)"),
])
def test_a_file_that_is_not_mcap_is_called_that(tmp_path, command, kind, content, message):
    bad = tmp_path / "RUN.mcap"
    bad.write_bytes(content)
    run = ms if kind == "six_bytes" else cli  # one kind through a real process: what a user sees
    line = one_line_error(run(*COMMANDS[command](bad, tmp_path)), command)
    assert line.startswith(f"metrostand {command}: {bad}: {message} — give a run log written by `metrostand run`")
    assert sorted(os.listdir(tmp_path)) == ["RUN.mcap"]  # no output file


@pytest.fixture(scope="module")
def truncated(tmp_path_factory) -> Path:
    """The calibration fixture cut at 60 % of its bytes: 110 of 147 points (FOV 3: 12)."""
    data = PAPER.read_bytes()
    cut = tmp_path_factory.mktemp("cut") / "RUN.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    return cut


END = "ends after point 110 (the run was interrupted?)"


@pytest.mark.parametrize("command", ["export", "calibrate", "diagnose"])
def test_a_truncated_log_is_used_with_a_warning_naming_its_points_per_fov(tmp_path, truncated, command):
    proc = cli(*COMMANDS[command](truncated, tmp_path))
    warning = f"metrostand {command}: warning: {truncated}: {END}; using the 110 points found (FOV 1: 49, FOV 2: 49, FOV 3: 12)"
    assert proc.stderr.splitlines()[0].startswith(warning), proc.stderr
    assert f"— `metrostand recover {truncated}` or `metrostand run … --resume {truncated}`" in proc.stderr.splitlines()[0]
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / OUTPUTS[command]).exists()


def test_a_truncated_log_is_refused_by_replay(tmp_path, truncated):
    line = one_line_error(cli(*COMMANDS["replay"](truncated, tmp_path)), "replay")
    assert line == (f"metrostand replay: {truncated}: {END} — `metrostand recover {truncated}` "
                    f"or `metrostand run … --resume {truncated}`")


def test_a_truncated_log_is_recovered_and_named_so(tmp_path, truncated):
    proc = cli(*COMMANDS["recover"](truncated, tmp_path))
    assert proc.returncode == 0 and f"{truncated}: truncated: {END}; 110 completed points" in proc.stdout
    fixed = RunLogReader(tmp_path / "fixed.mcap")
    assert not fixed.truncated and len(fixed.points()) == 110
    again = one_line_error(cli(*COMMANDS["recover"](truncated, tmp_path)), "recover")
    assert "fixed.mcap: exists already" in again  # a recovered file is not overwritten either


def test_a_run_log_without_points_is_one_line_on_calibrate(tmp_path):
    proc_file = tmp_path / "light_only.yaml"
    proc_file.write_text("name: light_only\nsteps:\n  - light: {on: true}\n")
    _, log = run_procedure(proc_file, ROOT / "procedures/stands/sim_paper_3fov.yaml", out=tmp_path / "empty.mcap",
                           seed=1, echo=lambda s: None)
    line = one_line_error(cli("calibrate", log, "--json", tmp_path / "cal.json"), "calibrate")
    assert line == f"metrostand calibrate: {log}: holds no completed point — calibrate a run log that measured points"
    header_only = _prefix(PAPER, 0, tmp_path / "header_only.mcap")
    line = one_line_error(cli("export", header_only, tmp_path / "ds"), "export")
    assert f"{header_only}: holds no completed point (ends after point 0 (the run was interrupted?))" in line


# -- a damaged (not truncated) log -------------------------------------------------------------------

def _chunk_holding(log: Path, offset: int) -> tuple[int, int]:
    """(start byte, points before it) of the chunk of the intact ``log`` that holds byte ``offset``."""
    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader, breakup_chunk

    with open(log, "rb") as f:
        start, points = 8, 0
        for rec in StreamReader(f, emit_chunks=True).records:
            end = f.tell()
            if isinstance(rec, Chunk):
                if start <= offset < end:
                    return start, points
                points += sum(1 for r in breakup_chunk(rec) if getattr(r, "channel_id", None) == point_channel(log))
            start = end
    raise AssertionError(f"no chunk holds byte {offset}")


def point_channel(log: Path) -> int:
    from mcap.reader import make_reader

    with open(log, "rb") as f:
        return next(c.id for c in make_reader(f).get_summary().channels.values() if c.topic == "/run/point")


@pytest.fixture(scope="module", params=["overwritten", "one_bit"])
def damaged(request, tmp_path_factory) -> tuple[Path, str]:
    """A copy of the complete calibration log with 5 kB in its middle overwritten (or one bit flipped there), and the
    error every command gives for it: the damaged chunk's start byte and the points before it, read from the intact file."""
    data = bytearray(PAPER.read_bytes())
    mid = len(data) // 2
    if request.param == "overwritten":
        data[mid:mid + 5000] = bytes((i * 7919 + 13) % 251 for i in range(5000))
        cause = "a chunk that does not decompress or parse: ZstdError"
    else:
        data[mid] ^= 0x10
        cause = "chunk CRC mismatch"
    log = tmp_path_factory.mktemp("damaged") / "RUN.mcap"
    log.write_bytes(bytes(data))
    start, points = _chunk_holding(PAPER, mid)
    assert 0 < points < 147
    return log, (f"{log}: damaged at byte {start} ({cause}) — the {points} points before it read, the rest does not, "
                 "so it is not used: restore the log from the archive (or another copy of it)")


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_a_damaged_log_is_refused_by_every_command_saying_where(tmp_path, damaged, command):
    log, expected = damaged
    assert one_line_error(cli(*COMMANDS[command](log, tmp_path)), command) == f"metrostand {command}: {expected}"
    assert not (tmp_path / OUTPUTS.get(command, "none")).exists()


def test_a_damaged_log_is_not_registered_nor_resumed(tmp_path, damaged):
    log, expected = damaged
    db = tmp_path / "a.sqlite"
    line = one_line_error(cli("archive", "add", log, "--db", db), "archive add")
    assert line == f"metrostand archive add: {expected}"
    line = one_line_error(cli("run", ROOT / "procedures/multi_fov_calibration.yaml", "--stand",
                              ROOT / "procedures/stands/sim_paper_3fov.yaml", "--resume", log), "run")
    assert line == f"metrostand run: {expected}"
