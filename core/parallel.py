"""Trials in parallel on the local cores: one process per core, one BLAS thread per process.

Each trial is a small dense problem (32 × 32 normal equations, 10⁴-row products); OpenBLAS's own
threads only compete with the other worker processes for the same cores.
"""
from __future__ import annotations

import os
from typing import Callable, Sequence, TypeVar

J = TypeVar("J")
R = TypeVar("R")

BLAS_THREAD_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")  # read when a BLAS library loads


def one_blas_thread_by_default() -> None:
    """One thread for the BLAS libraries loaded from now on, unless the environment already says how many
    (call it before numpy is imported: the CLI, the test session)."""
    for var in BLAS_THREAD_VARS:
        os.environ.setdefault(var, "1")


def _one_blas_thread() -> None:
    """Worker initializer: the BLAS libraries loaded already (inherited from the parent) are limited now,
    those the trials load later read the environment."""
    from threadpoolctl import threadpool_limits

    for var in BLAS_THREAD_VARS:
        os.environ[var] = "1"
    threadpool_limits(limits=1)


def map_trials(fn: Callable[[J], R], jobs: Sequence[J], workers: int | None = None) -> list[R]:
    """``[fn(j) for j in jobs]`` in order; in ``workers`` processes (None: all cores), in this process
    when ``workers`` is 1 or there is a single job."""
    if workers == 1 or len(jobs) <= 1:
        return [fn(j) for j in jobs]
    from concurrent.futures import ProcessPoolExecutor  # not at import: the CLI imports this module at start-up

    n = workers or os.cpu_count() or 1
    with ProcessPoolExecutor(max_workers=n, initializer=_one_blas_thread) as pool:
        return list(pool.map(fn, jobs, chunksize=max(1, len(jobs) // (4 * n))))
