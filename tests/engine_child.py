"""Child process of the SIGKILL tests: runs a procedure and, after ``stop_after`` points, waits to be killed.

``real`` mode runs procedures/multi_fov_calibration.yaml on procedures/stands/sim_paper_3fov.yaml with
the installed plugins; otherwise the small grid on the in-test fake sensor.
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


def main(out: str, stop_after: int, sets: str, real: bool) -> None:
    import json

    def progress(done: int, total: int) -> None:
        print(done, flush=True)
        if done == stop_after:
            time.sleep(600)  # the parent kills us here, between two points

    proc, stand, reg = files(real)
    run_procedure(proc, stand, registry=reg, out=out, sets=json.loads(sets), seed=11, progress=progress, echo=lambda s: None)


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]), sys.argv[3], sys.argv[4:] == ["real"])
