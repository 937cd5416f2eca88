"""Monte Carlo of a track: simulate it with fresh noise, run the paper's two stages, record the errors.

Each trial is a pure function of its job (truth, track with its lab times, σ, seed): the noise is the
simulator's counter-based stream, so a trial gives the same numbers in this process, in a local process
pool or on a dask.distributed cluster (:func:`metrostand.parallel.map_trials`).
"""
from __future__ import annotations

from typing import Any, Callable, Sequence

import numpy as np

from metrostand.parallel import map_trials
from metrostand.plugins.multifov.track import Track

from .information import INTRINSICS


def trial(job: tuple[dict[str, Any], dict[str, Any], Track, float, int]) -> dict[str, tuple[float, float]]:
    """``(nominal, truth, track, σ px, seed)`` → ``{quantity: (error, Cramér–Rao σ)}`` (intrinsics of every FOV,
    structure z-x-z angles and small-angle vectors)."""
    from metrostand.plugins.multifov.estimator import calibrate
    from metrostand.plugins.multifov.montecarlo import estimation_errors
    from metrostand.plugins.multifov.simulate import simulate_dataset

    nominal, truth, track, sigma_px, seed = job
    ds = simulate_dataset(nominal, truth, seed=seed, sigma_px=sigma_px, points=track)
    return estimation_errors(calibrate(ds), truth, INTRINSICS)


def run(nominal: dict[str, Any], truth: dict[str, Any], track: Track, sigma_px: float, trials: int, seed: int,
        workers: int | None = None, scheduler: str | None = None, progress: Callable[[int, int], None] | None = None
        ) -> list[dict[str, tuple[float, float]]]:
    """``trials`` trials with seeds ``seed·1000003 + t`` (``progress(done, total)`` as they come in)."""
    jobs = [(nominal, truth, track, sigma_px, seed * 1_000_003 + t) for t in range(trials)]
    return map_trials(trial, jobs, workers, scheduler=scheduler, progress=progress)


def summarise(results: Sequence[dict[str, tuple[float, float]]]) -> dict[str, dict[str, float]]:
    """Per quantity: RMSE, mean |error|, mean Cramér–Rao σ (RMS), over the trials."""
    out = {}
    for q in results[0]:
        e = np.array([r[q][0] for r in results])
        c = np.array([r[q][1] for r in results])
        out[q] = {"rmse": float(np.sqrt(np.mean(e ** 2))), "mean_abs": float(np.mean(np.abs(e))),
                  "crb": float(np.sqrt(np.mean(c ** 2)))}
    return out
