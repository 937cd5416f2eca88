"""Periodic errors sampled at a few inner-axis stations (issue 15): for each station count and period (resolved:
≥ 2.2 station steps, or not) and several random draws of amplitude and phase, whether the alias set of the
named encoder error contains the true period, whether the extended model is consistent (χ²/dof in its 99 %
band, no residual test failing) and whether any other cause is named. The fast version is
tests/test_diagnosis_consistency.py.

    .venv/bin/python benchmarks/bench_diagnose_aliases.py [--draws 2] [--step 2.0]
"""
from __future__ import annotations

import argparse
import os
import time
from concurrent.futures import ProcessPoolExecutor

CASES = [(4, 120.0), (4, 240.0), (6, 72.0), (6, 180.0), (8, 60.0), (8, 120.0), (12, 40.0), (12, 90.0)]


def _one(job: tuple[int, float, int, float]) -> dict:
    import numpy as np

    from metrostand.plugins.diagnosis import scenarios as sc
    from metrostand.plugins.diagnosis.diagnose import Problem, diagnose

    stations, period, seed, step = job
    rng = np.random.default_rng(seed)
    eff = {"id": "encoder_periodic_error", "axis": "inner", "period_deg": period,
           "amplitude": float(rng.uniform(4e-6, 1.5e-5)), "phase": float(rng.uniform(-np.pi, np.pi))}
    scen = sc.simulate("paper3", [eff], track_options=sc.TrackOptions(step_deg=step, inner_stations=stations), seed=seed)
    res = diagnose(Problem(scen.geometry, scen.obs, scen.nominal_values, centroid_sigma_px=0.05), alternatives=False).result
    enc = [c for c in res["causes"] if c["effect"] == "encoder_periodic_error"]
    periods = enc[0]["parameters"]["period_deg"].get("aliases", [enc[0]["settings"]["period_deg"]]) if enc else []
    block = next((a for a in res["aliases"] if a["axis"] == "inner"), None)
    return {"stations": stations, "period": period, "seed": seed, "resolved": period >= 2.2 * 360 / stations,
            "aliases": periods, "contains": bool(periods) and min(abs(p - period) / period for p in periods) < 0.02,
            "consistent": res["extended"]["consistent"], "chi2_dof": res["extended"]["chi2_dof"],
            "band": res["extended"]["chi2_dof_band"], "others": [c["effect"] for c in res["causes"] if c["effect"] != "encoder_periodic_error"],
            "separated_by": block["separated_by"] if block else []}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--draws", type=int, default=2)
    ap.add_argument("--step", type=float, default=2.0, help="grid step of the sweep at each station, deg")
    a = ap.parse_args()
    jobs = [(k, p, seed, a.step) for k, p in CASES for seed in range(1, a.draws + 1)]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=os.cpu_count()) as pool:
        rows = list(pool.map(_one, jobs))
    print("| stations | period ° | resolved | draw | alias set ° | contains truth | χ²/dof (99 % band) | consistent | other causes | separated by |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['stations']} | {r['period']:g} | {'yes' if r['resolved'] else 'no'} | {r['seed']} | "
              f"{', '.join(f'{p:.4g}' for p in r['aliases'])} | {'yes' if r['contains'] else 'NO'} | "
              f"{r['chi2_dof']:.3f} ({r['band'][0]:.3f}–{r['band'][1]:.3f}) | {'yes' if r['consistent'] else 'NO'} | "
              f"{', '.join(r['others']) or 'none'} | {'; '.join(r['separated_by']) or '–'} |")
    ok = sum(r["contains"] and r["consistent"] and not r["others"] for r in rows)
    print(f"\n{ok} of {len(rows)} cases: truth in the alias set, extended model consistent, no other cause "
          f"({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
