"""Replay: a recorded run (a committed fixture) replays without divergence; an edited procedure names its first divergent step."""
from __future__ import annotations

from pathlib import Path

import pytest

import engine_fakes
from metrostand.plugins.multifov.spots import frames_of
from metrostand.registry import Registry
from metrostand.replay import compare, replay
from metrostand.runlog import RunLogReader

FIXTURE = Path(__file__).parent / "engine_files" / "runs" / "small_grid_fake.mcap"


@pytest.fixture(scope="module")
def reg() -> Registry:
    return Registry(extra_plugins=[engine_fakes])


def test_recorded_run_replays_without_divergence(reg, tmp_path):
    rep = replay(FIXTURE, registry=reg, out=tmp_path / "replay.mcap")
    assert rep.divergence is None and rep.analysis_diffs == [] and rep.points == 18
    again = RunLogReader(tmp_path / "replay.mcap")
    def data(p):  # the measurement; the replay's clock and device snapshots are its own
        d = p.to_json()
        return {**{k: d[k] for k in ("seq", "tags", "angles_deg", "commanded_deg")}, "frames": frames_of(p.readings)}

    assert [data(p) for p in again.points()] == [data(p) for p in RunLogReader(FIXTURE).points()]


def test_edited_procedure_reports_the_first_divergent_step(reg, tmp_path):
    text = RunLogReader(FIXTURE).attachments["procedure"].decode()
    edited = tmp_path / "edited.yaml"
    edited.write_text(text.replace('step_deg: "${step_deg}"', "step_deg: 0.25"))
    rep = replay(FIXTURE, registry=reg, procedure=edited)
    assert rep.divergence.startswith("turntable: first divergence at step steps[1].loop[fov=1].steps[1].grid, point 1: "
                                     'the engine issued move {"targets": {"inner": 0.0, "middle": -0.25, "outer": 29.5}}, '
                                     'the recording has move {"targets": {"inner": 0.0, "middle": 0.0, "outer": 29.5}}')


def test_edited_procedure_with_fewer_commands_diverges_at_the_end(reg, tmp_path):
    text = RunLogReader(FIXTURE).attachments["procedure"].decode()
    edited = tmp_path / "edited.yaml"
    edited.write_text(text.replace("  - light: {on: false}\n", ""))
    rep = replay(FIXTURE, registry=reg, procedure=edited)
    assert rep.divergence is not None and "first divergence at the teardown" in rep.divergence and "the recording has set {\"on\": false} (step steps[2].light)" in rep.divergence


def test_compare_names_numeric_differences():
    assert compare({"a": [1.0, 2.0]}, {"a": [1.0, 2.0 + 1e-12]}) == []
    assert compare({"a": {"f": 64.4}}, {"a": {"f": 64.5}}) == [".a.f: 64.4 recorded, 64.5 replayed"]
    assert compare({"solver": {"seconds": 0.1, "solve_seconds": 2.0}}, {"solver": {"seconds": 0.3, "solve_seconds": 1.0}}) == []


def test_recorded_calibration_run_replays_to_the_same_calibration():
    """Regression fixture recorded with the sim_multifov sensor and the multifov_calibration analysis.

    A deliberate change of the estimator's numerics shows up here; after reviewing the differences,
    re-record with ``metrostand run procedures/multi_fov_calibration.yaml --stand
    procedures/stands/sim_paper_3fov.yaml --out tests/engine_files/runs/paper3_small.mcap --seed 21
    --set half_width_deg=1.5 --set step_deg=0.5 --set frames=3``.
    """
    reg = Registry()
    try:
        reg.analysis("multifov_calibration")
    except LookupError as exc:
        pytest.skip(f"multifov plugin not available: {exc}")
    rep = replay(FIXTURE.parent / "paper3_small.mcap", registry=reg)
    assert rep.divergence is None and rep.analysis_diffs == [] and rep.points == 147


@pytest.mark.parametrize("fixture", sorted((FIXTURE.parent).glob("*.mcap")), ids=lambda p: p.name)
def test_logs_written_before_generic_readings_load_as_their_json_says(fixture):
    """Every committed fixture predates binary readings: its points' readings are its JSON frames, value for value."""
    reader = RunLogReader(fixture)
    raw = list(reader.iter_topic("/run/point"))
    assert raw and all("frames" in d for d in raw)
    for d, p in zip(raw, reader.points(), strict=True):
        assert p.tags == {k: d[k] for k in ("fov", "index", "role")}
        (r,) = p.readings
        assert r.t_s.tolist() == d["frames"]["t_s"] and r.counter.tolist() == d["frames"]["counter"]
        got = [[[x for x in row if x == x] for row in a.tolist()] for a in r.values["spots"]]  # NaN pads dropped
        assert got == d["frames"]["spots"]


def test_replayed_calibration_is_bit_identical_to_the_recorded_runs(tmp_path):
    """The calibration from the old fixture's points and from its replay's new-format log agree exactly."""
    import yaml

    from metrostand.records import AnalysisContext

    reg = Registry()
    try:
        analysis = reg.analysis("multifov_calibration")
    except LookupError as exc:
        pytest.skip(f"multifov plugin not available: {exc}")
    fixture = FIXTURE.parent / "paper3_small.mcap"
    rep = replay(fixture, registry=reg, out=tmp_path / "replay.mcap")
    assert rep.divergence is None and rep.analysis_diffs == []
    docs = []
    for path in (fixture, tmp_path / "replay.mcap"):
        reader = RunLogReader(path)
        info = reader.run_info()
        ctx = AnalysisContext(yaml.safe_load(reader.attachments["stand"]), info["parameters"], tmp_path, info["seed"], {})
        docs.append(analysis.run(reader.points(), ctx))
    assert compare(docs[0], docs[1], rtol=0.0, atol=0.0) == []
