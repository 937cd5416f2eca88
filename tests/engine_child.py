"""Child process of the SIGKILL tests: runs a procedure and, after ``stop_after`` points, waits to be killed.

``real`` mode runs procedures/multi_fov_calibration.yaml on procedures/stands/sim_paper_3fov.yaml with
the installed plugins; otherwise the small grid on the in-test fake sensor. ``resume`` mode continues
the run log ``out`` in place (``stop_after`` and ``sets`` unused), printing the number of points done
after each and taking ``POINT_S`` seconds a point like a stand whose points take time, until it is
killed or done.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import engine_fakes
from metrostand.registry import Registry
from metrostand.session import run_procedure

FILES = Path(__file__).parent / "engine_files"


ROOT = Path(__file__).parent.parent


def files(real: bool) -> tuple[Path, Path, Registry]:
    if real:
        return ROOT / "procedures/multi_fov_calibration.yaml", ROOT / "procedures/stands/sim_paper_3fov.yaml", Registry()
    return FILES / "small_grid.yaml", FILES / "stand_fake_3fov.yaml", Registry(extra_plugins=[engine_fakes])


POINT_S = 0.01


def main(out: str, stop_after: int, sets: str, real: bool, resume: bool = False) -> None:
    import json

    if resume:
        proc, stand, reg = files(real)
        def slow(done: int, total: int) -> None:
            print(done, flush=True)
            time.sleep(POINT_S)

        run_procedure(proc, stand, registry=reg, resume=out, progress=slow, echo=lambda s: None)
        return

    def progress(done: int, total: int) -> None:
        print(done, flush=True)
        if done == stop_after:
            time.sleep(600)  # the parent kills us here, between two points

    proc, stand, reg = files(real)
    run_procedure(proc, stand, registry=reg, out=out, sets=json.loads(sets), seed=11, progress=progress, echo=lambda s: None)


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]), sys.argv[3], "real" in sys.argv[4:], "resume" in sys.argv[4:])
