"""A run killed with SIGKILL: every completed point reads back; recover repairs the file; resume gives the same result."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

import engine_fakes
from engine_fakes import measured
from metrostand.registry import Registry
from metrostand.runlog import RunLogReader, recover
from metrostand.session import run_procedure
from metrostand.cli import main as cli_main
from engine_child import files

HERE = Path(__file__).parent
SETS = {"fovs": [1, 2, 3], "half_width_deg": 0.5, "step_deg": 0.5, "frames": 3}


def _killed_run(out: Path, stop_after: int, sets: dict = SETS, real: bool = False) -> None:
    env = {**os.environ, "PYTHONPATH": str(HERE) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    child = subprocess.Popen([sys.executable, str(HERE / "engine_child.py"), str(out), str(stop_after), json.dumps(sets)]
                             + (["real"] if real else []),
                             stdout=subprocess.PIPE, text=True, env=env)
    for line in child.stdout:
        if int(line) == stop_after:
            break
    child.send_signal(signal.SIGKILL)
    child.wait(timeout=30)
    assert child.returncode == -signal.SIGKILL


def test_sigkill_then_read_recover_and_resume(tmp_path, capsys):
    reg = Registry(extra_plugins=[engine_fakes])
    killed = tmp_path / "killed.mcap"
    _killed_run(killed, 13)
    log = RunLogReader(killed)
    assert log.truncated
    assert [p.seq for p in log.points()] == list(range(13))
    assert all(len(p.samples("spots")) == 3 for p in log.points())

    assert cli_main(["recover", str(killed), "--out", str(tmp_path / "fixed.mcap")]) == 0
    assert "13 completed points" in capsys.readouterr().out
    fixed = RunLogReader(tmp_path / "fixed.mcap")
    assert not fixed.truncated and [measured(p) for p in fixed.points()] == [measured(p) for p in log.points()]

    full, _ = run_procedure(HERE / "engine_files/small_grid.yaml", HERE / "engine_files/stand_fake_3fov.yaml", registry=reg,
                            out=tmp_path / "full.mcap", sets=SETS, seed=11, echo=lambda s: None)
    resumed, out = run_procedure(HERE / "engine_files/small_grid.yaml", HERE / "engine_files/stand_fake_3fov.yaml", registry=reg,
                                 out=tmp_path / "resumed.mcap", resume=killed, echo=lambda s: None)
    assert [measured(p) for p in resumed.points] == [measured(p) for p in full.points]
    assert resumed.analyses == full.analyses
    assert not RunLogReader(out).truncated


def test_sigkilled_calibration_resumes_to_the_same_calibration(tmp_path):
    """The real thing: sim_multifov sensor and multifov_calibration analysis, killed mid-FOV-2."""
    proc, stand, reg = files(real=True)
    try:
        reg.device_kind("star_sensor", "sim_multifov"), reg.analysis("multifov_calibration")
    except LookupError as exc:
        pytest.skip(f"multifov plugin not available: {exc}")
    sets = {"half_width_deg": 2.0, "step_deg": 0.5, "frames": 5}
    killed = tmp_path / "killed.mcap"
    _killed_run(killed, 100, sets, real=True)
    assert [p.seq for p in RunLogReader(killed).points()] == list(range(100))
    full, _ = run_procedure(proc, stand, registry=reg, out=tmp_path / "full" / "run.mcap", sets=sets, seed=11, echo=lambda s: None)
    resumed, _ = run_procedure(proc, stand, registry=reg, out=tmp_path / "resumed" / "run.mcap", resume=killed, echo=lambda s: None)
    assert [p.to_json() for p in resumed.points] == [p.to_json() for p in full.points]
    a, b = full.analyses["multifov_calibration"], resumed.analyses["multifov_calibration"]
    def without_timing(doc):  # the solver block holds wall-clock seconds
        return {k: v for k, v in doc.items() if k != "solver"}

    assert a["parameters"] == b["parameters"] and a["structure"] == b["structure"] and a["metrics"] == b["metrics"]
    assert without_timing(a) == without_timing(b)
    on_disk = [json.loads((tmp_path / d / "run" / "calibration.json").read_text()) for d in ("full", "resumed")]
    assert without_timing(on_disk[0]) == without_timing(on_disk[1])


def test_a_resume_in_place_killed_at_random_moments_never_loses_a_completed_point(tmp_path):
    """``--resume X`` (X continued in place) SIGKILLed 10 times at random moments of its start and run:
    after every kill X reads back as MCAP and starts with every point it held before, unchanged; a last
    resume then completes it to exactly the points of an uninterrupted run."""
    import random
    import time

    reg = Registry(extra_plugins=[engine_fakes])
    sets = {**SETS, "half_width_deg": 3.0}  # 3 FOVs x 169 points, 10 ms each in the resuming child
    log = tmp_path / "run.mcap"
    _killed_run(log, 5, sets)
    env = {**os.environ, "PYTHONPATH": str(HERE) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    rng = random.Random(20261216)
    counts, switched = [5], []
    for trial in range(10):
        before, raw = [p.to_json() for p in RunLogReader(log).points()], log.read_bytes()
        child = subprocess.Popen([sys.executable, str(HERE / "engine_child.py"), str(log), "0", "{}", "resume"], env=env,
                                 stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        if trial % 2 == 0:  # a moment of its start: import, reading, the copy, the switch, the first points
            time.sleep(rng.uniform(0.0, 1.5))
        else:  # a moment within a point: after a random number of resumed points, and a random part of one
            for _, line in zip(range(rng.randint(1, 40)), child.stdout):
                pass
            time.sleep(rng.uniform(0.0, 0.01))
        child.send_signal(signal.SIGKILL)
        child.wait(timeout=30)
        child.stdout.close()
        after = [p.to_json() for p in RunLogReader(log).points()]
        assert after[: len(before)] == before, f"trial {trial}: completed points lost or changed"
        assert [p["seq"] for p in after] == list(range(len(after)))
        counts.append(len(after))
        switched.append(log.read_bytes() != raw)
    assert counts[-1] > counts[0], f"no kill came after a resumed point: {counts}"  # the odd trials make sure
    full, _ = run_procedure(HERE / "engine_files/small_grid.yaml", HERE / "engine_files/stand_fake_3fov.yaml", registry=reg,
                            out=tmp_path / "full.mcap", sets=sets, seed=11, echo=lambda s: None)
    if counts[-1] < len(full.points):
        resumed, out = run_procedure(HERE / "engine_files/small_grid.yaml", HERE / "engine_files/stand_fake_3fov.yaml",
                                     registry=reg, resume=log, echo=lambda s: None)
        assert out == log and [p.to_json() for p in resumed.points] == [p.to_json() for p in full.points]
    done = RunLogReader(log)
    assert not done.truncated and [p.to_json() for p in done.points()] == [p.to_json() for p in full.points]
    assert not list(tmp_path.glob(".run.mcap.resuming-*"))  # copies of resumes killed before their switch: removed
    print("points after each kill:", counts, "copy switched in:", switched)
