"""Live view: a run sent to a rerun memory recording logs stage angles, spots per FOV and residuals."""
from __future__ import annotations

from pathlib import Path

import pytest

import engine_fakes
from metrostand.registry import Registry
from metrostand.session import run_procedure

FILES = Path(__file__).parent / "engine_files"


def test_run_logs_entities_to_rerun(tmp_path):
    pytest.importorskip("rerun")
    from metrostand.liveview import LiveView

    live = LiveView("memory")
    run_procedure(FILES / "small_grid.yaml", FILES / "stand_fake_3fov.yaml", registry=Registry(extra_plugins=[engine_fakes]),
                  out=tmp_path / "r.mcap", sets={"fovs": [1, 2], "half_width_deg": 0.5, "step_deg": 0.5, "frames": 1},
                  seed=2, live=live, echo=lambda s: None)
    live.close()
    rrd = tmp_path / "live.rrd"
    rrd.write_bytes(live.memory.drain_as_bytes())
    from rerun.chunk import RrdReader  # the locked rerun's reader (rerun.dataframe went in 0.46)

    entities = {chunk.entity_path for chunk in RrdReader(str(rrd)).stream()}
    assert {"/stage/turntable/outer/commanded", "/stage/reported/middle", "/sensor/fov1/spot", "/sensor/fov2/spot",
            "/sensor/fov1/image", "/analysis/mean_spots/fov1/residuals", "/analysis/mean_spots/residual_px"} <= entities
