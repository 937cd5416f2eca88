"""``--seed`` reproduces an emulated run: two runs of one seed on a noisy emulated stand give bit-identical
calibrations.

The emulated star sensor streams frames whatever the driver does; each capture asks it to number its
next frames by their place in the run (``sync``, on by default with an in-process emulator), and the
centroid noise is keyed on (seed, that number, FOV slot), so which frames a capture gets no longer
depends on when it began. The grid is small (±2° in 2° steps, 3 frames a point, 27 points): the fit is
poorly determined there, which does not matter for reproducibility.
"""
import json
from pathlib import Path

from metrostand.conformance.runs import run_emulated
from metrostand.plugins.multifov.spots import frames_of
from metrostand.runlog import RunLogReader

ROOT = Path(__file__).resolve().parents[1]
PROCEDURE = ROOT / "procedures" / "multi_fov_calibration.yaml"
SMALL = {"half_width_deg": 2.0, "step_deg": 2.0, "frames": 3, "settle_s": 0.0}


def _frames(path):
    out = []
    reader = RunLogReader(path)
    for topic, _, data in reader.messages:
        if topic == "/sensor/sensor/readings":
            out += [(f.counter, [(s.fov, s.u_px, s.v_px) for s in f.spots]) for f in frames_of(reader.readings(topic, data)[2])]
    return out


def _without_timings(doc):
    """The calibration without the solver's wall-clock ``*seconds`` (the fields that are timing by nature)."""
    if isinstance(doc, dict):
        return {k: _without_timings(v) for k, v in doc.items() if not k.endswith("seconds")}
    if isinstance(doc, list):
        return [_without_timings(v) for v in doc]
    return doc


def test_one_seed_gives_bit_identical_emulated_calibrations(tmp_path):
    runs = [run_emulated(PROCEDURE, ROOT / "procedures" / "stands" / "emu_serial.yaml", tmp_path / f"run{k}.mcap", sets=SMALL,
                         seed=5) for k in range(2)]
    for run in runs:
        assert run.error is None, run.error
        assert len(run.result.points) == 27
    first, second = (json.dumps(_without_timings(r.result.analyses["multifov_calibration"]), sort_keys=True, default=float)
                     for r in runs)
    assert first == second  # every value, σ, correlation, residual and solver count, to the last bit
    assert '"parameters"' in first
    frames = [_frames(tmp_path / f"run{k}.mcap") for k in range(2)]
    assert frames[0] == frames[1] and len(frames[0]) == 27 * 3
    assert sum(len(spots) for _, spots in frames[0]) > 0
