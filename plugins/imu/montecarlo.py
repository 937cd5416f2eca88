"""Monte Carlo of the base fit on the 24-position + rate procedure against its Cramér–Rao bound.

One fixed random truth; each trial draws new white noise, fits the 24 base parameters and records the
error and the bound (the Jacobian's, at the fitted values, with the stated σ). Per parameter: RMSE/CRLB and
the share of trials whose error lies within the reported 1σ (Gaussian: 68.3 %; 63–73 % for 200 trials is
± 2.3 binomial σ).
"""
from __future__ import annotations

from typing import Any

import numpy as np

from metrostand.parallel import map_trials

from .model import BASE_NAMES

DESIGN = {"name": "positions24_rates", "static_s": 2.0, "rate_s": 1.0, "rate_hz": 100.0}


def trial(job: tuple[int, int, dict[str, Any]]) -> dict[str, Any]:
    seed, truth_seed, des = job
    from .calibrate import fit_dataset
    from .simulate import design, simulate, true_parameters

    truth = true_parameters(np.random.default_rng(truth_seed))
    ds = simulate(design(des["name"], static_s=des["static_s"], rate_s=des["rate_s"]), truth, fs=des["rate_hz"], seed=seed)
    res = fit_dataset(ds)
    err = np.array([res.value(k) - truth[k] for k in BASE_NAMES])
    return {"error": err.tolist(), "sigma": res.sigma[:24].tolist(), "crb": res.crb_sigma[:24].tolist()}


def run(trials: int, seed: int = 1, workers: int | None = None, des: dict[str, Any] | None = None) -> dict[str, Any]:
    des = dict(DESIGN if des is None else des)
    out = map_trials(trial, [(seed * 100003 + k, seed, des) for k in range(trials)], workers)
    err = np.array([o["error"] for o in out])
    sig = np.array([o["sigma"] for o in out])
    crb = np.array([o["crb"] for o in out])
    rmse = np.sqrt(np.mean(err**2, axis=0))
    ratio = rmse / np.sqrt(np.mean(crb**2, axis=0))
    cover = np.mean(np.abs(err) <= sig, axis=0)
    rows = {k: {"rmse": float(rmse[i]), "crlb": float(np.sqrt(np.mean(crb[:, i] ** 2))), "rmse_over_crlb": float(ratio[i]),
                "coverage_1sigma": float(cover[i])} for i, k in enumerate(BASE_NAMES)}
    return {"trials": trials, "seed": seed, "design": des, "parameters": rows,
            "worst_rmse_over_crlb": float(ratio.max()), "coverage_range": [float(cover.min()), float(cover.max())],
            "coverage_pooled": float(cover.mean())}


def table_markdown(doc: dict[str, Any]) -> str:
    lines = [f"Monte Carlo, {doc['trials']} trials, design {doc['design']['name']} "
             f"({doc['design']['static_s']:g} s statics, {doc['design']['rate_s']:g} s rates, {doc['design']['rate_hz']:g} Hz)",
             "", "| parameter | RMSE | CRLB | RMSE/CRLB | 1σ coverage |", "| --- | --- | --- | --- | --- |"]
    for k, r in doc["parameters"].items():
        lines.append(f"| {k} | {r['rmse']:.3g} | {r['crlb']:.3g} | {r['rmse_over_crlb']:.3f} | {100 * r['coverage_1sigma']:.1f} % |")
    lines.append(f"\nworst RMSE/CRLB {doc['worst_rmse_over_crlb']:.3f}; coverage {100 * doc['coverage_range'][0]:.1f}–"
                 f"{100 * doc['coverage_range'][1]:.1f} % (pooled {100 * doc['coverage_pooled']:.1f} %)")
    return "\n".join(lines)
