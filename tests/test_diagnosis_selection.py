"""The diagnosis names a hidden catalogue effect (alone or with another), recovers its parameters within
3σ and gains on the test points; an effect the track cannot see is listed under ``unobservable``."""
from __future__ import annotations

import numpy as np
import pytest

from metrostand.plugins.diagnosis import scenarios as sc
from metrostand.plugins.diagnosis.diagnose import Problem, diagnose
from metrostand.plugins.effects import extensions
from metrostand.plugins.effects.encoder_periodic_error import normalise

EXT = {e.id: e.factory for e in extensions()}
SMALL = dict(step_deg=0.8)  # 11 x 11 points per FOV
TRACK = {  # a track under which each effect is observable
    "axis_nonorthogonality": dict(inner_stations=4),
    "encoder_periodic_error": dict(step_deg=0.5, half_width_deg=2.5),
    "focal_drift": dict(order="shuffled", move_s=30.0),
    "star_simulator_drift": dict(order="shuffled", move_s=30.0),
}


def hidden(eids: list[str], seed: int, geometry: str = "paper3") -> tuple[sc.Scenario, dict]:
    rng = np.random.default_rng(seed)
    fovs = (1, 2, 3) if geometry == "paper3" else (1, 2)
    effects, opts = [], dict(SMALL)
    for eid in eids:
        values = EXT[eid].draw(rng, fovs)
        if eid == "encoder_periodic_error":
            values.update(axis=str(rng.choice(["outer", "middle"])), period_deg=float(rng.uniform(1.5, 4.0)))
        if eid == "outliers":
            values.update(fraction=0.003, magnitude_px=float(rng.uniform(2, 6)), seed=seed)
        effects.append({"id": eid, **values})
        opts.update(TRACK.get(eid, {}))
    scen = sc.simulate(geometry, effects, track_options=sc.TrackOptions(**opts), seed=seed)
    d = diagnose(Problem(scen.geometry, scen.obs, scen.nominal_values, centroid_sigma_px=0.05), alternatives=False)
    return scen, d.result


def _check_recovery(scen: sc.Scenario, cause: dict) -> None:
    m, eid = scen.truth_model, cause["effect"]
    for name, v in cause["parameters"].items():
        if v.get("setting") or f"{eid}.{name}" not in m.layout.index:
            continue
        true = scen.p_true[m.layout.index[f"{eid}.{name}"]]
        if eid == "encoder_periodic_error":
            amp, ph = normalise(scen.p_true[m.layout.index[f"{eid}.amplitude"]], scen.p_true[m.layout.index[f"{eid}.phase"]])
            true = amp if name == "amplitude" else ph
            err = (v["value"] - true + np.pi) % (2 * np.pi) - np.pi if name == "phase" else v["value"] - true
        else:
            err = v["value"] - true
        assert abs(err) < 3 * v["sigma"], f"{eid}.{name}: {v['value']:.4g} ± {v['sigma']:.2g}, truth {true:.4g}"


def _gain(result: dict) -> float:
    rms = lambda d: float(np.sqrt(np.mean(np.square(list(d.values())))))  # noqa: E731
    b, e = result["baseline"], result["extended"]
    return rms(b["intra_fov_rad"]) + rms(b["inter_fov_rad"]) - rms(e["intra_fov_rad"]) - rms(e["inter_fov_rad"])


@pytest.mark.parametrize("eid", sorted(EXT))
def test_a_hidden_effect_is_named_recovered_and_gains(eid: str) -> None:
    scen, res = hidden([eid], seed=11)
    assert [c["effect"] for c in res["causes"]] == [eid]
    _check_recovery(scen, res["causes"][0])
    assert _gain(res) > 0
    assert eid not in res["unobservable"]


@pytest.mark.parametrize("pair", [("centroid_pixel_phase", "radial_distortion_high_order"),
                                  ("encoder_periodic_error", "detector_tilt"),
                                  ("axis_nonorthogonality", "centroid_pixel_phase"),
                                  ("outliers", "radial_distortion_high_order")])
def test_a_pair_of_hidden_effects_is_named(pair: tuple[str, str]) -> None:
    scen, res = hidden(list(pair), seed=5)
    assert sorted(c["effect"] for c in res["causes"]) == sorted(pair)
    for c in res["causes"]:
        _check_recovery(scen, c)
    assert _gain(res) > 0


def test_axis_nonorthogonality_on_the_papers_track_is_listed_unobservable() -> None:
    rng = np.random.default_rng(2)
    values = EXT["axis_nonorthogonality"].draw(rng, (1, 2, 3))
    scen = sc.simulate("paper3", [{"id": "axis_nonorthogonality", **values}], track_options=sc.TrackOptions(**SMALL), seed=2)
    res = diagnose(Problem(scen.geometry, scen.obs, scen.nominal_values, centroid_sigma_px=0.05)).result
    assert res["causes"] == []
    assert "axis_nonorthogonality" in res["unobservable"]
    row = next(o for o in res["observability"] if o["effect"] == "axis_nonorthogonality")
    assert row["hidden_bias"]["inter_fov_rad"] > 1e-6  # it hides a real calibration bias
    assert "4 inner-axis stations per FOV" in row["revealed_by"]
