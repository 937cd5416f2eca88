"""metrostand.parallel: trials in worker processes run with one BLAS thread, whatever the parent's environment."""
from __future__ import annotations

import os
import subprocess
import sys

from metrostand.parallel import BLAS_THREAD_VARS

SCRIPT = """
from metrostand.parallel import map_trials

def threads(_):
    import numpy, scipy.linalg  # loaded in the worker, after the pool started
    from threadpoolctl import threadpool_info
    return sorted({i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"})

if __name__ == "__main__":
    print(map_trials(threads, [0, 1, 2, 3], workers=2))
"""


def test_workers_use_one_blas_thread_also_for_libraries_they_load(tmp_path):
    script = tmp_path / "trials.py"
    script.write_text(SCRIPT)
    env = {k: v for k, v in os.environ.items() if k not in BLAS_THREAD_VARS}
    run = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, env=env, timeout=120)
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip() == "[[1], [1], [1], [1]]", run.stdout


def _square(x: int) -> int:
    return x * x


def test_progress_counts_the_results_in_order_and_leaves_them_unchanged():
    from metrostand.parallel import map_trials

    for workers in (1, 2):
        calls: list[tuple[int, int]] = []
        assert map_trials(_square, list(range(9)), workers=workers, progress=lambda d, t: calls.append((d, t))) == [
            x * x for x in range(9)]
        assert calls == [(k, 9) for k in range(1, 10)], workers
