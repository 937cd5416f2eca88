"""Diagnosis benchmarks (issue 5): wall time of ``metrostand diagnose`` on a 3-FOV data set of 33 k frames
(paper track, 10 frames per point, start-up included; median of 3), and the false-alarm rate on clean
simulated data (seeds over both geometries, in parallel on the local cores).

    .venv/bin/python benchmarks/bench_diagnose.py [--seeds 40] [--step 0.8]
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path


def timing(runs: int = 3) -> None:
    from metrostand.plugins.multifov import protocols
    from metrostand.plugins.multifov.dataset import write_dataset
    from metrostand.plugins.multifov.simulate import simulate_dataset

    nominal, truth = protocols.builtin("paper3")
    ds = simulate_dataset(nominal, truth, frames_per_point=10, seed=1)
    with tempfile.TemporaryDirectory() as tmp:
        path = write_dataset(ds, tmp)
        exe = Path(sys.executable).with_name("metrostand")
        walls = []
        for _ in range(runs):
            t0 = time.perf_counter()
            subprocess.run([str(exe), "diagnose", str(path), "--json", os.path.join(tmp, "out.json")], check=True,
                           stdout=subprocess.DEVNULL)
            walls.append(time.perf_counter() - t0)
    print(f"diagnose, 3 FOVs, {len(ds.frames)} frames: median wall {statistics.median(walls):.1f} s "
          f"(runs {', '.join(f'{w:.1f}' for w in walls)}; target < 60 s)")


def _clean(args: tuple[str, int, float]) -> tuple[str, int, list[str]]:
    from metrostand.plugins.diagnosis import scenarios as sc
    from metrostand.plugins.diagnosis.diagnose import Problem, diagnose

    geometry, seed, step = args
    scen = sc.simulate(geometry, track_options=sc.TrackOptions(step_deg=step), seed=1000 + 2 * seed + (geometry == "dual"))
    res = diagnose(Problem(scen.geometry, scen.obs, scen.nominal_values, centroid_sigma_px=0.05), alternatives=False).result
    return geometry, seed, [c["effect"] for c in res["causes"]]


def false_alarms(seeds: int, step: float) -> None:
    jobs = [(g, s, step) for s in range(seeds // 2) for g in ("paper3", "dual")]
    if not jobs:
        return
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=os.cpu_count()) as pool:
        out = list(pool.map(_clean, jobs))
    alarms = [(g, s, named) for g, s, named in out if named]
    print(f"false alarms on clean data: {len(alarms)} of {len(out)} = {100 * len(alarms) / len(out):.1f} % "
          f"(grid step {step}°, α = 0.01 per diagnosis; {time.perf_counter() - t0:.0f} s)")
    for g, s, named in alarms:
        print(f"    {g} seed {s}: named {', '.join(named)}")


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=40)
    ap.add_argument("--step", type=float, default=0.8, help="grid step of the false-alarm runs, deg (0.25: paper track)")
    ap.add_argument("--skip-timing", action="store_true")
    a = ap.parse_args()
    if not a.skip_timing:
        timing()
    false_alarms(a.seeds, a.step)
