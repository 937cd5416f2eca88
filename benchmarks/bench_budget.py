"""Uncertainty budget (docs/uncertainty.md): linear against adaptive Monte Carlo on the paper protocol, and the
coverage check in simulation.

* ``agreement``: the paper protocol (3 FOVs × 33 × 33 points × 30 frames) simulated, the budget with the Type B
  inputs of ``procedures/stands/sim_paper_3fov.yaml``, then JCGM 101's adaptive Monte Carlo (``--batch``,
  ``--n-dig``) through the estimator, and JCGM 101 §8's comparison per measurand (printed: u_c, u_MC, δ,
  d_low, d_high, agree) with the wall time and trials.
* ``coverage``: ``--trials`` simulations with the Type B errors applied (the true angles are the reported ones
  plus errors drawn from the stand's declared distributions), each calibrated and budgeted: the share of
  measurands whose 95 % interval ±U covers the truth, and the share ±t·u_A (Type A alone) covers. Protocol
  ``--step``/``--frames``/``--sigma-px``; inputs the stand's, minus ``--drop`` ones.

Run: ``OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_budget.py agreement|coverage [options]``.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
STAND = REPO / "procedures" / "stands" / "sim_paper_3fov.yaml"


def load() -> str:
    one, five, _ = os.getloadavg()
    return f"load average {one:.1f} (1 min), {five:.1f} (5 min) on {os.cpu_count()} cores"


def agreement(args: argparse.Namespace) -> dict:
    from metrostand.plugins.multifov import protocols
    from metrostand.plugins.multifov.dataset import write_dataset
    from metrostand.plugins.multifov.simulate import simulate_dataset
    from metrostand.plugins.uncertainty.commands import budget_document

    nominal, truth = protocols.builtin("paper3")
    ds = simulate_dataset(nominal, truth, frames_per_point=args.frames, seed=args.seed)
    with tempfile.TemporaryDirectory() as tmp:
        path = write_dataset(ds, Path(tmp) / "ds")
        t0 = time.perf_counter()
        doc = budget_document(str(path), str(args.stand), mc=True, batch=args.batch, n_dig=args.n_dig,
                              max_trials=args.max_trials, seed=args.seed, workers=args.workers)
        wall = time.perf_counter() - t0
    mc = doc["monte_carlo"]
    print(f"paper protocol, {args.frames} frames; Monte Carlo: {mc['trials']} trials in {mc['batches']} batches of {mc['batch_size']}, "
          f"{'stable' if mc['converged'] else 'NOT stable'} at n_dig = {mc['n_dig']}; wall {wall:.0f} s; {load()}")
    print(f"{'measurand':>12} {'u_A':>10} {'u_c':>10} {'u_MC':>10} {'delta':>9} {'d_low':>9} {'d_high':>9} agree")
    for m, c in zip(doc["measurands"], doc["comparison"]):
        r = mc["measurands"][m["key"]]
        print(f"{m['key']:>12} {m['type_a']['standard_uncertainty']:10.3g} {m['combined_standard_uncertainty']:10.4g} "
              f"{r['standard_uncertainty']:10.4g} {c['delta']:9.2g} {c['d_low']:9.2g} {c['d_high']:9.2g} {c['agree']}")
    bad = [c["key"] for c in doc["comparison"] if not c["agree"]]
    print(f"disagree beyond JCGM 101's tolerance: {', '.join(bad) or 'none'}")
    return {"wall_s": wall, "monte_carlo": {k: v for k, v in mc.items() if k != "measurands"}, "disagree": bad,
            "comparison": doc["comparison"]}


def coverage(args: argparse.Namespace) -> dict:
    from metrostand.plugins.multifov import coverage as cov, protocols
    from metrostand.plugins.multifov.names import BUDGET_QUANTITIES
    from metrostand.plugins.uncertainty.inputs import stand_inputs
    from metrostand.registry import default_registry
    from metrostand.stand import load_stand

    inputs = [x for x in stand_inputs(load_stand(args.stand, default_registry()), BUDGET_QUANTITIES) if x.id not in args.drop]
    nominal, truth = protocols.builtin("paper3")
    t0 = time.perf_counter()
    r = cov.run(nominal, truth, inputs, args.trials, seed=args.seed, sigma_px=args.sigma_px, workers=args.workers,
                frames_per_point=args.frames, step_deg=args.step)
    wall = time.perf_counter() - t0
    print(f"{args.trials} trials × {r['measurands']} measurands; step {args.step} deg, {args.frames} frames, σ {args.sigma_px} px; "
          f"inputs: {', '.join(x.id for x in inputs)}; wall {wall:.0f} s; {load()}")
    print(f"covered by ±U: {r['covered_full']:.4f}; by ±t·u_A (Type A alone): {r['covered_type_a']:.4f}; "
          f"rms of error/(U/1.96): {r['z_rms_full']:.3f}")
    for k, v in r["per_measurand"].items():
        print(f"{k:>12}: ±U {v['full']:.3f}  ±t·u_A {v['type_a']:.3f}")
    return {**r, "wall_s": wall}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("what", choices=("agreement", "coverage"))
    p.add_argument("--stand", default=str(STAND))
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--workers", type=int, default=None)
    p.add_argument("--frames", type=int, default=None, help="frames per point (agreement: 30; coverage: 5)")
    p.add_argument("--batch", type=int, default=10_000)
    p.add_argument("--n-dig", type=int, default=2)
    p.add_argument("--max-trials", type=int, default=200_000)
    p.add_argument("--trials", type=int, default=1000)
    p.add_argument("--step", type=float, default=1.0)
    p.add_argument("--sigma-px", type=float, default=0.001)
    p.add_argument("--drop", action="append", default=None, help="leave this input out (coverage; default: star_simulator.divergence)")
    p.add_argument("--json", help="write the figures here")
    args = p.parse_args()
    if args.drop is None:
        args.drop = ["star_simulator.divergence"]
    if args.frames is None:
        args.frames = 30 if args.what == "agreement" else 5
    out = agreement(args) if args.what == "agreement" else coverage(args)
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))
    sys.stdout.flush()


if __name__ == "__main__":
    main()
