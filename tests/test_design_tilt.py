"""``metrostand design`` and ``metrostand diagnose`` agree on ``detector_tilt`` (QA finding 5 of the star path).

At zero distortion a tilt is exactly a FOV rotation, focal length and principal point, whatever its size: design used to
test the effects there (the nominal block states no distortion) and called the tilt "not revealable by any track"
(2.7e-11σ on its pool), while diagnose, linearised at the fitted distortion, named it. Design now tests the effects at
the nominal values with the lens' a-priori distortion (plugins/design/tracks.py ``effect_point``)."""
from __future__ import annotations

from pathlib import Path

import pytest

from metrostand.plugins.design import information as inf
from metrostand.plugins.design.commands import pool_significance, stand_setup
from metrostand.plugins.design.margin import given
from metrostand.plugins.design.search import MIN_SIGNIFICANCE, Problem, point_obs, significances
from metrostand.plugins.design.tracks import Candidate, layout, timed_track
from metrostand.plugins.diagnosis.diagnose import registry_effects, transfer
from metrostand.plugins.multifov.model import MultiFovModel

STAND = Path(__file__).resolve().parents[1] / "procedures" / "stands" / "sim_paper_3fov.yaml"
TILT = {"id": "detector_tilt", "tau_x": 3e-3, "tau_y": -2e-3}  # the QA's tilt, about its stated size 3e-3 rad
TRACK = Candidate(half_width_deg=4.0, side=9, inner_stations=4, frames=5)  # the QA's 9 × 9 points of 5 frames, 4 stations
POOL = Candidate(half_width_deg=5.0, side=9, inner_stations=4)


@pytest.fixture(scope="module")
def setup():
    return stand_setup(STAND)


def _problem(setup, prior=None) -> Problem:
    tilt = registry_effects()["detector_tilt"]()
    return Problem(setup.nominal, setup.timing, setup.sigma_px, {}, [tilt], **({"prior": prior} if prior else {}))


def test_a_track_diagnose_shows_reveals_a_detector_tilt_is_revealable_by_design(setup) -> None:
    """The QA's track with the QA's tilt: diagnose names it; design finds it revealable (≥ 5σ on its pool and on this
    very track), and linearised where diagnose is (its base fit) design's σ of every τ is diagnose's fitted σ."""
    from metrostand.plugins.diagnosis.commands import problem_from_dataset
    from metrostand.plugins.diagnosis.diagnose import diagnose
    from metrostand.plugins.multifov.simulate import build_effects, simulate_dataset

    track, _ = timed_track(layout(setup.nominal, TRACK), TRACK, setup.timing)
    ds = simulate_dataset(setup.nominal, setup.truth, seed=3, sigma_px=setup.sigma_px, effects=build_effects([TILT]), points=track)
    d = diagnose(problem_from_dataset(ds), alternatives=False)
    (cause,) = [c for c in d.result["causes"] if c["effect"] == "detector_tilt"]
    problem = _problem(setup)
    obs, frames = point_obs(track)
    on_track = significances(problem, obs, frames)["detector_tilt"]
    on_pool = pool_significance(problem, POOL)["detector_tilt"]
    stage = d.extended  # design's significance where diagnose linearises: its fitted values, the tilt at 0
    (tilt,) = [e for e in stage.effects if e.id == "detector_tilt"]
    base = MultiFovModel(stage.model.geometry)
    keys = tilt.keys(stage.model.layout)
    z = inf.effect_significance(base, transfer(stage.model, stage.fit.p, base), obs, frames, setup.sigma_px, tilt)["z"]
    stated = tilt.stated()["tau_x"]
    ratio = {k: stated / zk / cause["parameters"][k.split(".", 1)[1]]["sigma"] for k, zk in zip(keys, z)}
    print(f"diagnose: {cause['evidence']}; design: {on_track:.2f}σ on the track, {on_pool:.1f}σ on the pool; "
          f"design σ / diagnose σ at diagnose's values: {', '.join(f'{k} {v:.3f}' for k, v in ratio.items())}")
    assert on_track >= MIN_SIGNIFICANCE and on_pool >= MIN_SIGNIFICANCE
    assert all(abs(v - 1) < 0.1 for v in ratio.values()), ratio


def test_at_zero_distortion_a_tilt_is_absorbed_on_every_track(setup) -> None:
    """With the lens' distortion stated zero (``--a-priori q1=0 ...``) the tilt's signature lies in the span of the base
    parameters on the whole pool: design lists it as not revealable, and says so from its significance."""
    flat = given([(k, 0.0) for k in ("q1", "q2", "p1", "p2")])
    assert pool_significance(_problem(setup, flat), POOL)["detector_tilt"] < 1e-6
