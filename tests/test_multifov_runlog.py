"""A run log is a data set: export it, calibrate the export and the log itself, get the run's own result."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from metrostand.runlog import RunLogReader

RUN = Path(__file__).parent / "engine_files" / "runs" / "paper3_small.mcap"
EXE = str(Path(sys.executable).with_name("metrostand"))


def _f1(doc: dict) -> float:
    return doc["parameters"]["fovs"]["1"]["f"]["value"]


def test_export_and_calibrate_reproduce_the_runs_own_calibration(tmp_path):
    recorded = next(RunLogReader(RUN).iter_topic("/analysis/multifov_calibration"))
    subprocess.run([EXE, "export", str(RUN), str(tmp_path / "ds")], check=True, capture_output=True)
    header = (tmp_path / "ds" / "observations.csv").read_text().splitlines()[0].split(",")
    assert {"fov", "point", "frame", "t_s", "outer_deg", "middle_deg", "inner_deg", "u_px", "v_px", "role"} <= set(header)
    for source, out in ((tmp_path / "ds" / "dataset.yaml", "a.json"), (RUN, "b.json")):
        subprocess.run([EXE, "calibrate", str(source), "--json", str(tmp_path / out)], check=True, capture_output=True)
        doc = json.loads((tmp_path / out).read_text())
        assert abs(_f1(doc) - _f1(recorded)) <= 1e-6 * doc["parameters"]["fovs"]["1"]["f"]["sigma"]
        assert doc["metrics"]["test_points"] == recorded["metrics"]["test_points"]
