"""Experiment-design benchmarks (issue 14) on the paper's sensor and stand (procedures/stands/sim_paper_3fov.yaml):

1. design search time (both candidate families, stop-and-stare grids and swept rasters, the bound and the rounded
   allocation included; median of ``--repeat`` runs; target < 5 min here), with every effect required at ≥ 5σ at the
   sizes of 3. (``effects_check.HIDDEN``, as ``--effect-scale``); which family won and by how much;
2. the Monte Carlo of the designed track against the paper's protocol (``--trials``, ≥ 200 for issue 14): RMSE per
   quantity, design / paper, and the throughput in trials per second per core; the same for the best track of the
   family that lost (a swept track simulated frame by frame, each its own point at its mid-exposure angles);
3. the four effects the paper's track hides: on the paper's track the residual RMS with the effect over the one
   without (same noise) and whether the diagnosis names it; on the designed track whether it is named and the
   structure error with the effect fitted, in σ.

    .venv/bin/python benchmarks/bench_design.py [--repeat 3] [--trials 200] [--workers 2] [--json OUT.json]
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from pathlib import Path

STAND = Path(__file__).resolve().parents[1] / "procedures" / "stands" / "sim_paper_3fov.yaml"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--trials", type=int, default=200)
    ap.add_argument("--workers", type=int, default=os.cpu_count())
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    from metrostand.parallel import one_blas_thread_by_default

    one_blas_thread_by_default()
    import numpy as np

    from metrostand.plugins.design import effects_check, verify
    from metrostand.plugins.design.commands import design, stand_setup
    from metrostand.plugins.design.report import families_line
    from metrostand.plugins.design.sweeps import SweepCandidate, sweep_layout, track_of
    from metrostand.plugins.design.tracks import PAPER, layout, timed_track

    out: dict = {"load_before": os.getloadavg()}
    walls, doc = [], None
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        doc = design(STAND, workers=args.workers, effect_scale=list(effects_check.hidden_scales().items()))
        walls.append(time.perf_counter() - t0)
    d = doc["design"]
    print(f"design search: median {statistics.median(walls):.0f} s (runs {', '.join(f'{w:.0f}' for w in walls)}; "
          f"{doc['search']['candidates']} candidates, {args.workers} workers; target < 300 s); load {os.getloadavg()[0]:.1f}")
    print(f"designed ({d['family']}): {d['candidate']}, {d['points']} points, {d['lab_time_s']:.0f} s = {d['lab_time_over_paper']:.3f} "
          f"of the paper's {doc['paper']['lab_time_s']:.0f} s; bound {doc['bound']['seconds_lower']:.0f} s ({doc['bound']['over_paper']:.3f})")
    print(families_line(doc["families"]))
    out.update(search_walls_s=walls, design={k: v for k, v in doc.items() if k not in ("layout", "track", "prior")})

    setup = stand_setup(STAND)
    design_track, _ = track_of(doc["layout"], doc["track"], setup.timing)
    paper_track, _ = timed_track(layout(setup.nominal, PAPER, prior=doc["prior"]), PAPER, setup.timing)
    tracks = {"design": design_track, "paper": paper_track}
    sweep = doc["families"]["sweep"]
    if d["family"] != "sweep" and sweep is not None:  # the losing family's best: does its prediction hold too?
        cand = SweepCandidate(**{k: v for k, v in sweep["candidate"].items() if k != "spacing_deg"})
        tracks["best_sweep"], _ = track_of(sweep_layout(setup.nominal, cand, doc["prior"]), cand, setup.timing)
    mc = {}
    for name, track in tracks.items():
        t0 = time.perf_counter()
        res = verify.run(setup.nominal, setup.truth, track, setup.sigma_px, args.trials, 1, args.workers)
        wall = time.perf_counter() - t0
        mc[name] = {"summary": verify.summarise(res), "wall_s": wall, "trials_per_s_per_core": args.trials / wall / args.workers}
        print(f"Monte Carlo {name}: {args.trials} trials in {wall:.0f} s = {mc[name]['trials_per_s_per_core']:.3f} trials/s/core "
              f"(load {os.getloadavg()[0]:.1f})")
    out["monte_carlo"] = mc
    for name in [n for n in mc if n != "paper"]:
        ratios = {q: mc[name]["summary"][q]["rmse"] / mc["paper"]["summary"][q]["rmse"] for q in doc["targets"]}
        worst = max(ratios, key=ratios.get)
        print(f"RMSE {name} / paper over {len(ratios)} quantities: max {ratios[worst]:.3f} ({worst}), median "
              f"{statistics.median(ratios.values()):.3f}; all <= 1: {all(r <= 1 for r in ratios.values())}")
        out["monte_carlo"][f"{name}_rmse_ratio"] = ratios

    effects = {}
    for eid, values in effects_check.HIDDEN.items():
        paper = effects_check.check(setup.nominal, setup.truth, paper_track, setup.sigma_px, {"id": eid, **values}, seed=21)
        base = effects_check.residual_rms(setup.nominal, setup.truth, paper_track, setup.sigma_px, None, seed=21)
        with_effect = effects_check.residual_rms(setup.nominal, setup.truth, paper_track, setup.sigma_px, {"id": eid, **values}, seed=21)
        designed = effects_check.check(setup.nominal, setup.truth, design_track, setup.sigma_px, {"id": eid, **values}, seed=21)
        effects[eid] = {"values": values, "paper_residual_ratio": with_effect / base, "paper_named": paper["named"],
                        "design": designed}
        print(f"{eid} {values}: paper track residual RMS x{with_effect / base:.4f}, named there: {paper['named']}; designed track: "
              f"named {designed['named']} (causes {designed['causes']}), structure |err|/σ max "
              f"{max(abs(v) for v in designed['structure_z'].values()):.2f}")
    out["effects"] = effects
    out["load_after"] = os.getloadavg()
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1, default=float))
    del np


if __name__ == "__main__":
    main()
