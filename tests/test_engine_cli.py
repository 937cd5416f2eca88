"""The core commands end to end through ``metrostand`` (installed plugins only)."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from metrostand.parallel import BLAS_THREAD_VARS

FILES = Path(__file__).parent / "engine_files"
STAND, PROC = FILES / "stand_sim_nosensor.yaml", FILES / "track_only.yaml"


def ms(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "metrostand.cli", *args], capture_output=True, text=True, stdin=subprocess.DEVNULL)


def test_run_dry_run_replay_recover(tmp_path):
    dry = ms("run", str(PROC), "--stand", str(STAND), "--dry-run")
    assert dry.returncode == 0 and "3 points, estimated duration" in dry.stdout and "steps[1].track" in dry.stdout
    bad = ms("run", str(PROC), "--stand", str(STAND), "--dry-run", "--set", "outer_max=12")
    assert bad.returncode == 2 and "point 1: stage 'turntable' axis outer target 12 deg outside the soft limits [-10, 10]" in bad.stderr
    typo = ms("run", str(PROC), "--stand", str(STAND), "--set", "outer_max=far")
    assert typo.returncode == 2 and "--set outer_max: expected float" in typo.stderr
    out = tmp_path / "run.mcap"
    run = ms("run", str(PROC), "--stand", str(STAND), "--out", str(out), "--seed", "5")
    assert run.returncode == 0, run.stderr
    assert f"run log: {out} (3 points)" in run.stdout
    rep = ms("replay", str(out))
    assert rep.returncode == 0 and "replayed 3 points, same commands" in rep.stdout
    edited = tmp_path / "edited.yaml"
    edited.write_text(PROC.read_text().replace("middle: 2", "middle: 3"))
    rep = ms("replay", str(out), "--procedure", str(edited))
    assert rep.returncode == 5 and "first divergence at step steps[1].track, point 2" in rep.stderr
    rec = ms("recover", str(out))
    assert rec.returncode == 0 and "complete; 3 completed points" in rec.stdout
    assert (tmp_path / "run-recovered.mcap").exists()


def test_cli_runs_one_blas_thread_unless_told_otherwise():
    """Small dense problems only: OpenBLAS's threads made one 33 k-frame calibration 180 ms instead of 6 ms."""
    import os

    code = "import metrostand.cli, numpy, threadpoolctl; print(threadpoolctl.threadpool_info()[0]['num_threads'])"
    env = {k: v for k, v in os.environ.items() if k not in BLAS_THREAD_VARS}
    default = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    told = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env={**env, "OPENBLAS_NUM_THREADS": "2"})
    assert default.stdout.strip() == "1", default.stderr
    assert told.stdout.strip() == "2", told.stderr
