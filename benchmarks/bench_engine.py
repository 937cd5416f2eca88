"""Engine benchmark: the full paper protocol (3 FOVs x 1089 points x 30 frames) on the simulated stand with MCAP logging.

Prints the wall time of each run, the median, the run log's size and the per-point cost. Targets
(issue 2): under 30 s wall on a 2-core machine, under 50 MB of log. The analysis and report steps are
left out (this measures the engine; ``--with-analysis`` keeps them). Without the multifov plugin's
``star_sensor/sim_multifov`` the in-test pinhole sensor stands in (said so in the output).

    .venv/bin/python benchmarks/bench_engine.py [--runs 3] [--profile] [--with-analysis]
"""
from __future__ import annotations

import argparse
import cProfile
import pstats
import statistics
import sys
import tempfile
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
PROC = ROOT / "procedures" / "multi_fov_calibration.yaml"


def setup(tmp: Path, with_analysis: bool) -> tuple[Path, Path, object, str]:
    from metrostand.registry import PluginError, Registry

    reg = Registry()
    stand, sensor = ROOT / "procedures" / "stands" / "sim_paper_3fov.yaml", "sim_multifov (multifov plugin)"
    try:
        reg.device_kind("star_sensor", "sim_multifov")
    except PluginError:
        sys.path.insert(0, str(ROOT / "tests"))
        import engine_fakes

        reg = Registry(extra_plugins=[engine_fakes])
        stand, sensor = ROOT / "tests" / "engine_files" / "stand_fake_3fov.yaml", "in-test pinhole stand-in (sim_multifov not installed)"
    from metrostand.validation import Loader

    proc = yaml.load(PROC.read_text(), Loader=Loader)
    if not with_analysis:
        proc["steps"] = [s for s in proc["steps"] if next(iter(s)) not in ("analysis", "report")]
    path = tmp / "bench_procedure.yaml"
    path.write_text(yaml.safe_dump(proc, sort_keys=False))
    return path, stand, reg, sensor


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--profile", action="store_true", help="profile one run, print the top functions")
    ap.add_argument("--with-analysis", action="store_true")
    args = ap.parse_args()
    from metrostand.session import run_procedure

    with tempfile.TemporaryDirectory() as tmpd:
        tmp = Path(tmpd)
        proc, stand, reg, sensor = setup(tmp, args.with_analysis)
        print(f"procedure: {PROC.relative_to(ROOT)} (3 FOVs x 33 x 33 points x 30 frames), stand: {stand.relative_to(ROOT)}")
        print(f"sensor: {sensor}")
        walls, sizes = [], []
        for i in range(args.runs):
            out = tmp / f"run{i}.mcap"
            prof = cProfile.Profile() if args.profile and i == 0 else None
            t0 = time.perf_counter()
            if prof:
                prof.enable()
            result, _ = run_procedure(proc, stand, registry=reg, out=out, seed=1234 + i, echo=lambda s: None)
            if prof:
                prof.disable()
            walls.append(time.perf_counter() - t0)
            sizes.append(out.stat().st_size)
            n = len(result.points)
            print(f"run {i + 1}: {walls[-1]:.2f} s wall, {n} points, {sizes[-1] / 1e6:.1f} MB, {1e3 * walls[-1] / n:.2f} ms/point")
            if prof:
                pstats.Stats(prof).sort_stats("cumulative").print_stats(25)
        med = statistics.median(walls)
        print(f"median: {med:.2f} s wall (target < 30 s, ratio {med / 30:.2f}), log {statistics.median(sizes) / 1e6:.1f} MB "
              f"(target < 50 MB, ratio {statistics.median(sizes) / 50e6:.2f}), {1e3 * med / n:.2f} ms/point")


if __name__ == "__main__":
    main()
