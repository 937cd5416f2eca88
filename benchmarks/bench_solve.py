"""Two-stage solve on the paper protocol (3 FOVs × 1089 points, 30 frames averaged) against scipy baselines.

Side by side in one run, medians of several runs taken in alternation (all three see the same machine
load; wall and CPU time, and the load average before and after):
  * metrostand: ``estimator.calibrate`` (block-assembled LM, analytic closed-form Jacobian);
  * scipy.optimize.least_squares (MINPACK ``lm``) with a finite-difference Jacobian (``2-point``) on the same
    residuals (same model, weights, start values and free sets per stage);
  * for reference, the same with the analytic Jacobian as a dense matrix;
and the wall time of ``metrostand calibrate`` (start-up included) on a 3-FOV data set of 33 k frames.

Run: ``OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_solve.py [--rounds N]``.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from metrostand.parallel import BLAS_THREAD_VARS
from metrostand.plugins.multifov import protocols
from metrostand.plugins.multifov.dataset import write_dataset
from metrostand.plugins.multifov.estimator import _Problem, calibrate, free_mask, stage_keys
from metrostand.plugins.multifov.model import DISTORTION_NAMES, PINHOLE_FOV_NAMES, MultiFovModel
from metrostand.plugins.multifov.simulate import simulate_dataset, truth_model


def scipy_two_stage(obs, geometry, nominal, jac: str) -> tuple[np.ndarray, int]:
    """Both stages with scipy.optimize.least_squares (method lm); ``jac`` '2-point' or 'analytic'.
    Returns the parameters and the number of model evaluations (finite-difference ones included)."""
    from scipy.optimize import least_squares

    model = MultiFovModel(geometry)
    p = model.vector(fovs=nominal)
    nfev = 0
    for names in (PINHOLE_FOV_NAMES, PINHOLE_FOV_NAMES + DISTORTION_NAMES):
        mask = free_mask(model, stage_keys(model, names))
        prob = _Problem(model, obs, mask)
        base = p.copy()

        def full(x, base=base, mask=mask):
            q = base.copy()
            q[mask] = x
            return q

        fun = lambda x, prob=prob: -prob.residuals(full(x)).reshape(-1)  # noqa: E731
        jfun = (lambda x, prob=prob: prob.dense_jac(prob.normal(full(x))[3])) if jac == "analytic" else "2-point"
        res = least_squares(fun, p[mask], jac=jfun, method="lm", x_scale="jac", xtol=1e-12, ftol=1e-12)
        p = full(res.x)
        nfev += prob.nfev
    return p, nfev


def median_time(fn, runs: int) -> tuple[float, object]:
    out, ts = None, []
    for _ in range(runs):
        t = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t)
    return float(np.median(ts)), out


def interleaved(fns: dict, rounds: int, per_round: dict) -> dict:
    """Wall and CPU times of several functions run in alternation (so that all see the same machine load):
    per name, (median wall s, median CPU s, last result)."""
    wall: dict = {k: [] for k in fns}
    cpu: dict = {k: [] for k in fns}
    last: dict = {}
    for _ in range(rounds):
        for k, fn in fns.items():
            for _ in range(per_round.get(k, 1)):
                t, c = time.perf_counter(), time.process_time()
                last[k] = fn()
                wall[k].append(time.perf_counter() - t)
                cpu[k].append(time.process_time() - c)
    return {k: (float(np.median(wall[k])), float(np.median(cpu[k])), last[k]) for k in fns}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=7, help="rounds of (5 fast solves, each baseline once)")
    args = ap.parse_args()
    nominal, truth = protocols.builtin("paper3")
    ds = simulate_dataset(nominal, truth, frames_per_point=30, seed=5, test_every=0)
    obs, geometry, nom = ds.points(), ds.geometry(), ds.nominal_values()
    _, p_true = truth_model(geometry, truth)
    print(f"paper protocol: {len(obs)} points ({len(ds.frames)} frames), {MultiFovModel(geometry).layout.size} parameters")
    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")

    calibrate((obs, geometry, nom))  # warm-up
    t = interleaved({"ours": lambda: calibrate((obs, geometry, nom)),
                     "fd": lambda: scipy_two_stage(obs, geometry, nom, "2-point"),
                     "analytic": lambda: scipy_two_stage(obs, geometry, nom, "analytic")},
                    args.rounds, {"ours": 5})
    (w_ours, c_ours, res), (w_fd, c_fd, (p_fd, nfev_fd)), (w_an, c_an, (_, nfev_an)) = t["ours"], t["fd"], t["analytic"]
    n_ours, n_b = 5 * args.rounds, args.rounds
    print(f"metrostand calibrate (2 stages):      {w_ours * 1e3:8.1f} ms wall, {c_ours * 1e3:6.1f} ms CPU, medians of {n_ours}  "
          f"(iterations {res.stage1.iterations} + {res.stage2.iterations}, model evaluations {res.stage1.nfev} + "
          f"{res.stage2.nfev}, {res.stage1.njev} + {res.stage2.njev} of them with the Jacobian)")
    print(f"scipy least_squares lm, 2-point FD:   {w_fd * 1e3:8.1f} ms wall, {c_fd * 1e3:6.1f} ms CPU, medians of {n_b}  ({nfev_fd} model evaluations, finite differences included)")
    print(f"scipy least_squares lm, analytic J:   {w_an * 1e3:8.1f} ms wall, {c_an * 1e3:6.1f} ms CPU, medians of {n_b}  ({nfev_an} model evaluations)")
    print(f"speed-up vs finite differences: {w_fd / w_ours:.1f}x wall ({c_fd / c_ours:.1f}x CPU)   "
          f"vs scipy with our Jacobian: {w_an / w_ours:.1f}x wall ({c_an / c_ours:.1f}x CPU)")
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    sig = res.stage2.sigma[res.stage2.free]
    f = res.stage2.free
    print(f"agreement: max |ours - FD baseline| = {np.max(np.abs(res.p[f] - p_fd[f]) / sig):.2e} σ, "
          f"max |ours - truth| = {np.max(np.abs(res.p[f] - p_true[f]) / sig):.2f} σ")

    with tempfile.TemporaryDirectory() as tmp:
        small = simulate_dataset(nominal, truth, frames_per_point=10, seed=6)
        path = write_dataset(small, tmp)
        exe = Path(sys.executable).with_name("metrostand")
        cmd = [str(exe), "calibrate", str(path), "--json", str(Path(tmp) / "out.json")]
        # the user's environment, not this benchmark's one-BLAS-thread setting (the CLI sets its own default)
        env = {k: v for k, v in os.environ.items() if k not in BLAS_THREAD_VARS}
        subprocess.run(cmd, check=True, capture_output=True, env=env)  # warm the file cache
        t_cli, _ = median_time(lambda: subprocess.run(cmd, check=True, capture_output=True, env=env), 5)
        print(f"metrostand calibrate CLI, {len(small.frames)} frames: {t_cli:.3f} s wall median of 5 (start-up included)")


if __name__ == "__main__":
    main()
