"""Child process of the SIGKILL test: runs the small grid and, after ``stop_after`` points, waits to be killed."""
from __future__ import annotations

import sys
import time
from pathlib import Path

import engine_fakes
from metrostand.registry import Registry
from metrostand.session import run_procedure

FILES = Path(__file__).parent / "engine_files"


def main(out: str, stop_after: int, sets: str) -> None:
    import json

    def progress(done: int, total: int) -> None:
        print(done, flush=True)
        if done == stop_after:
            time.sleep(600)  # the parent kills us here, between two points

    run_procedure(FILES / "small_grid.yaml", FILES / "stand_fake_3fov.yaml", registry=Registry(extra_plugins=[engine_fakes]),
                  out=out, sets=json.loads(sets), seed=11, progress=progress, echo=lambda s: None)


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]), sys.argv[3])
