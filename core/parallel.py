"""Trials in parallel on the local cores (one process per core, one BLAS thread per process), or on an existing
dask.distributed cluster given its scheduler address.

Each trial is a small dense problem (32 × 32 normal equations, 10⁴-row products); OpenBLAS's own
threads only compete with the other worker processes for the same cores. On a cluster every trial runs
with one BLAS thread too, so a trial gives the same numbers wherever it runs (same seed, same job).
"""
from __future__ import annotations

import os
from typing import Callable, Iterable, Sequence, TypeVar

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


def map_trials(fn: Callable[[J], R], jobs: Sequence[J], workers: int | None = None, scheduler: str | None = None,
               progress: Callable[[int, int], None] | None = None) -> list[R]:
    """``[fn(j) for j in jobs]`` in order; on the dask.distributed cluster at ``scheduler`` (``tcp://HOST:PORT``)
    when given, else in ``workers`` processes (None: all cores), in this process when ``workers`` is 1 or
    there is a single job. ``progress(done, total)`` is called as results come in (the results are the same)."""
    if scheduler is not None:
        return _on_cluster(fn, jobs, scheduler, progress)
    if workers == 1 or len(jobs) <= 1:
        return _counted((fn(j) for j in jobs), len(jobs), progress)
    from concurrent.futures import ProcessPoolExecutor  # not at import: the CLI imports this module at start-up

    n = workers or os.cpu_count() or 1
    with ProcessPoolExecutor(max_workers=n, initializer=_one_blas_thread) as pool:
        return _counted(pool.map(fn, jobs, chunksize=max(1, len(jobs) // (4 * n))), len(jobs), progress)


def _counted(results: Iterable[R], total: int, progress: Callable[[int, int], None] | None) -> list[R]:
    """The results in order, ``progress(done, total)`` after each."""
    out = []
    for r in results:
        out.append(r)
        if progress is not None:
            progress(len(out), total)
    return out


# How long a --scheduler address has to answer dask's handshake (s). A scheduler answers in milliseconds on a LAN and
# a few seconds ride out a loaded host; dask retries a refused connection until this timeout (its own default, 30 s,
# was how long a scheduler that is not there held the design command up before it said so).
CONNECT_TIMEOUT_S = 5.0


def _one_thread_call(fn: Callable[[J], R], job: J) -> R:
    """``fn(job)`` with one BLAS thread (a cluster worker's threads are its own business otherwise)."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1):
        return fn(job)


def scheduler_address(text: str) -> str:
    """``text`` when it is a dask scheduler address (``tcp://HOST:PORT``), else ``argparse.ArgumentTypeError`` saying
    why: an argparse type for ``--scheduler``, so that a malformed one is refused before any work (and not after
    dask's connect timeout)."""
    import argparse

    from distributed.comm import parse_address
    from distributed.comm.addressing import parse_host_port

    try:
        parse_host_port(parse_address(text)[1])
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected tcp://HOST:PORT, got {text!r} ({exc})") from None
    return text


def _no_scheduler(address: str) -> Exception:
    from .errors import UserError

    host_port = address.split("://", 1)[-1]
    host, _, port = host_port.rpartition(":")
    return UserError(f"no dask scheduler answers at {address}",
                     hint=f"start one with 'dask scheduler --host {host} --port {port}' (or dask-jobqueue, Kubernetes) "
                          f"or leave --scheduler out")


def check_scheduler(address: str) -> None:
    """A UserError unless a dask scheduler at ``address`` answers dask's handshake within :data:`CONNECT_TIMEOUT_S`:
    a command calls it before any work. No ``Client`` is made for the check (one whose connection fails prints
    its ``__del__``'s traceback when it is collected)."""
    import asyncio

    from distributed.comm import connect

    async def handshake() -> None:
        comm = await connect(address, timeout=CONNECT_TIMEOUT_S)
        await comm.close()

    try:
        asyncio.run(handshake())
    except Exception:  # refused, timed out, or something that is no dask scheduler answered (its bytes are no handshake)
        raise _no_scheduler(address) from None


def _on_cluster(fn: Callable[[J], R], jobs: Sequence[J], address: str, progress: Callable[[int, int], None] | None = None) -> list[R]:
    """The jobs on the cluster at ``address``, results in job order; an unreachable scheduler is a UserError."""
    from functools import partial

    from .errors import UserError

    try:
        from distributed import Client
    except ImportError:  # pragma: no cover - a dependency; only a broken install lacks it
        raise UserError("--scheduler needs the dask.distributed package", hint="pip install -c requirements.lock -e .") from None
    check_scheduler(address)
    try:
        client = Client(address, timeout=CONNECT_TIMEOUT_S, set_as_default=False)
    except (OSError, TimeoutError, ValueError):  # it answered the check just now: gone since
        raise _no_scheduler(address) from None
    with client:
        futures = client.map(partial(_one_thread_call, fn), list(jobs), pure=False)
        if progress is not None:
            from distributed import as_completed

            _counted(as_completed(futures), len(futures), progress)
        return client.gather(futures)
