"""Monte Carlo of the base fit on the 24-position + rate procedure against its Cramér–Rao bound.

One fixed random truth; each trial draws new white noise, fits the 24 base parameters and records the
error, the reported σ and the bound (the Jacobian's, at the fitted values, with the stated σ). Per
parameter: RMSE/CRLB, the empirical spread of the errors over the mean reported σ, and the share of trials
whose error lies within the reported 1σ (Gaussian: 68.27 %). The binomial σ of one parameter's coverage is
√(0.683 · 0.317 / trials): 3.3 % for 200 trials, where the band 63–73 % is −1.6 … +1.4 σ and one of 24
parameters outside it is the rule, not a defect; 0.74 % for 4000 trials (the default), where it is ±6 σ.

``sigma_source``: ``descriptor`` (the data set states the noise: σ is the bound) or ``static_scatter`` (the
noise estimated from the scatter within the statics, each triad's rows scaled by its χ²/dof when above 1).
"""
from __future__ import annotations

from typing import Any, Callable

import numpy as np

from metrostand.parallel import map_trials

from .model import BASE_NAMES

DESIGN = {"name": "positions24_rates", "static_s": 2.0, "rate_s": 1.0, "rate_hz": 100.0, "sigma_source": "descriptor"}
TRIALS = 4000
SIGMA_SOURCES = ("descriptor", "static_scatter")


def trial(job: tuple[int, int, dict[str, Any]]) -> dict[str, Any]:
    seed, truth_seed, des = job
    from .calibrate import fit_dataset
    from .simulate import design, simulate, true_parameters

    truth = true_parameters(np.random.default_rng(truth_seed))
    ds = simulate(design(des["name"], static_s=des["static_s"], rate_s=des["rate_s"]), truth, fs=des["rate_hz"], seed=seed)
    if des.get("sigma_source", "descriptor") == "static_scatter":
        ds.noise = None
    res = fit_dataset(ds)
    err = np.array([res.value(k) - truth[k] for k in BASE_NAMES])
    return {"error": err.tolist(), "sigma": res.sigma[:24].tolist(), "crb": res.crb_sigma[:24].tolist(),
            "chi2_dof": res.chi2_dof}


def run(trials: int = TRIALS, seed: int = 1, workers: int | None = None, des: dict[str, Any] | None = None,
        progress: Callable[[int, int], None] | None = None) -> dict[str, Any]:
    des = {**DESIGN, **(des or {})}
    out = map_trials(trial, [(seed * 100003 + k, seed, des) for k in range(trials)], workers, progress=progress)
    err = np.array([o["error"] for o in out])
    sig = np.array([o["sigma"] for o in out])
    crb = np.array([o["crb"] for o in out])
    rmse = np.sqrt(np.mean(err**2, axis=0))
    crlb = np.sqrt(np.mean(crb**2, axis=0))
    ratio = rmse / crlb
    spread = err.std(axis=0, ddof=1) / np.sqrt(np.mean(sig**2, axis=0)) if trials > 1 else np.full(24, np.nan)
    cover = np.mean(np.abs(err) <= sig, axis=0)
    rows = {k: {"rmse": float(rmse[i]), "crlb": float(crlb[i]), "rmse_over_crlb": float(ratio[i]),
                "sd_over_sigma": float(spread[i]), "coverage_1sigma": float(cover[i])} for i, k in enumerate(BASE_NAMES)}
    return {"trials": trials, "seed": seed, "design": des, "parameters": rows,
            "worst_rmse_over_crlb": float(ratio.max()), "rmse_over_crlb_range": [float(ratio.min()), float(ratio.max())],
            "sd_over_sigma_range": [float(np.min(spread)), float(np.max(spread))],
            "coverage_range": [float(cover.min()), float(cover.max())], "coverage_pooled": float(cover.mean()),
            "coverage_binomial_sigma": float(np.sqrt(0.6827 * 0.3173 / trials)),
            "chi2_dof_mean": float(np.mean([o["chi2_dof"] for o in out]))}


def table_markdown(doc: dict[str, Any]) -> str:
    d = doc["design"]
    lines = [f"Monte Carlo, {doc['trials']} trials, design {d['name']} ({d['static_s']:g} s statics, {d['rate_s']:g} s rates, "
             f"{d['rate_hz']:g} Hz), σ from the {d.get('sigma_source', 'descriptor').replace('_', ' ')}",
             "", "| parameter | RMSE | CRLB | RMSE/CRLB | spread/σ | 1σ coverage |", "| --- | --- | --- | --- | --- | --- |"]
    for k, r in doc["parameters"].items():
        lines.append(f"| {k} | {r['rmse']:.3g} | {r['crlb']:.3g} | {r['rmse_over_crlb']:.3f} | {r['sd_over_sigma']:.3f} | "
                     f"{100 * r['coverage_1sigma']:.1f} % |")
    lo, hi = doc["rmse_over_crlb_range"]
    lines.append(f"\nRMSE/CRLB {lo:.3f}–{hi:.3f}; spread/σ {doc['sd_over_sigma_range'][0]:.3f}–{doc['sd_over_sigma_range'][1]:.3f}; "
                 f"coverage {100 * doc['coverage_range'][0]:.1f}–{100 * doc['coverage_range'][1]:.1f} % (pooled "
                 f"{100 * doc['coverage_pooled']:.2f} %; binomial σ per parameter {100 * doc['coverage_binomial_sigma']:.2f} %); "
                 f"mean χ²/dof {doc['chi2_dof_mean']:.4f}")
    return "\n".join(lines)
