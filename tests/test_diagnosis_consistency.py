"""After the selection the extended model is tested like the base one (issue 15): periodic errors sampled at a
few inner-axis stations are named with the periods they alias with, and the extended model is consistent;
an effect outside the catalogue is reported as unexplained, not forced onto the nearest catalogue effect."""
from __future__ import annotations

import numpy as np
import pytest

from metrostand.plugins.diagnosis import scenarios as sc
from metrostand.plugins.diagnosis.commands import summary_lines
from metrostand.plugins.diagnosis.diagnose import Problem, diagnose
from metrostand.plugins.effects.common import CatalogueEffect, spec
from metrostand.plugins.multifov.model import StageContext, Tangent

STATIONS = dict(step_deg=2.0)  # 5 x 5 points per station: the inner stations carry the periodic error


def _diagnose(effects: list, seed: int, **track) -> tuple[sc.Scenario, dict]:
    scen = sc.simulate("paper3", effects, track_options=sc.TrackOptions(**{**STATIONS, **track}), seed=seed)
    return scen, diagnose(Problem(scen.geometry, scen.obs, scen.nominal_values, centroid_sigma_px=0.05),
                          alternatives=False).result


def _check_consistent_alone(res: dict, eid: str) -> None:
    ext = res["extended"]
    assert [c["effect"] for c in res["causes"]] == [eid], res["causes"]
    assert ext["consistent"] and res["unexplained"] is None, ext["failing_tests"]
    lo, hi = ext["chi2_dof_band"]
    assert lo <= ext["chi2_dof"] <= hi
    assert summary_lines(res)[0].startswith("extended model consistent")


# stations (step 360/K) and periods: resolved (≥ 2.2 steps) or not, each with two random draws
@pytest.mark.parametrize("stations, period", [(4, 240.0), (6, 72.0), (8, 60.0)])
@pytest.mark.parametrize("seed", [1, 2])
def test_periodic_inner_error_on_few_stations_is_named_with_its_aliases(stations: int, period: float, seed: int) -> None:
    rng = np.random.default_rng(seed)
    eff = {"id": "encoder_periodic_error", "axis": "inner", "period_deg": period,
           "amplitude": float(rng.uniform(4e-6, 1.5e-5)), "phase": float(rng.uniform(-np.pi, np.pi))}
    _, res = _diagnose([eff], seed, inner_stations=stations)
    _check_consistent_alone(res, "encoder_periodic_error")
    cause = res["causes"][0]
    assert cause["settings"]["axis"] == "inner"
    periods = cause["parameters"]["period_deg"].get("aliases", [cause["settings"]["period_deg"]])
    assert min(abs(p - period) / period for p in periods) < 0.02, periods
    if len(periods) > 1:  # named with the ambiguity, and the tracks that would separate the aliases
        block = next(a for a in res["aliases"] if a["axis"] == "inner")
        assert "period ambiguous" in cause["evidence"] and block["separated_by"]
        assert block["noncentrality_now"] < min(t["noncentrality_min"] for t in block["tracks"])


class QuadraticElevationDrift(CatalogueEffect):
    """Outside the catalogue (simulation only): the star's elevation drifts quadratically about the middle
    of the run, ``β(t) = β + accel · (t − t_mid)²`` (rad, s)."""

    id = "test_quadratic_elevation_drift"
    global_params = (spec("accel", "rad/s²", 1e-12, "quadratic elevation drift"),)
    settings_names = ("t_mid",)

    def star(self, ctx: StageContext, v: Tangent) -> Tangent:
        vv = v.value
        alpha, beta = np.arctan2(vv[:, 1], vv[:, 0]), np.arctan2(vv[:, 2], np.hypot(vv[:, 0], vv[:, 1]))
        b1 = beta + ctx.param("accel", self).value * (ctx.t_s - float(self.settings["t_mid"])) ** 2
        return Tangent(np.stack([np.cos(alpha) * np.cos(b1), np.sin(alpha) * np.cos(b1), np.sin(b1)], -1), None)


@pytest.mark.parametrize("seed", [3, 4])
def test_an_effect_outside_the_catalogue_is_unexplained_not_forced_in(seed: int) -> None:
    track = sc.TrackOptions(step_deg=1.0)
    probe = sc.simulate("paper3", [], track_options=track, seed=seed)
    t_mid = 0.5 * (probe.obs.t_s.min() + probe.obs.t_s.max())
    accel = 3e-5 / (t_mid - probe.obs.t_s.min()) ** 2  # 30 µrad (0.35 px) at the ends of the run
    scen = sc.simulate("paper3", [QuadraticElevationDrift(accel=accel, t_mid=t_mid)], track_options=track, seed=seed)
    res = diagnose(Problem(scen.geometry, scen.obs, scen.nominal_values, centroid_sigma_px=0.05), alternatives=False).result
    assert res["causes"] == [], [c["effect"] for c in res["causes"]]
    assert not res["extended"]["consistent"]
    u = res["unexplained"]
    assert u["variable"] == "time" and u["structure_px"] > 0.01
    assert u["hidden_bias"]["inter_fov_rad"] > 0
    assert summary_lines(res)[0].startswith("extended model NOT consistent") and "vs time" in summary_lines(res)[0]


def test_failing_tests_are_bonferroni_at_alpha_over_the_tests_worst_first() -> None:
    from metrostand.plugins.diagnosis.diagnose import failing_tests
    from metrostand.plugins.diagnosis.structure import StructureTest

    ps = {"radius": 0.003, "image_position": 1e-6, "magnitude": 0.004, "subpixel_phase": 0.02}  # α / 4 = 0.0025 at α 0.01
    rows = [{"variable": v, "p_value": p} for v, p in ps.items()]
    assert [r["variable"] for r in failing_tests(rows, 0.01, lambda r: r["p_value"])] == ["image_position"]
    assert [r["variable"] for r in failing_tests(rows, 0.02, lambda r: r["p_value"])] == ["image_position", "radius", "magnitude"]
    tests = [StructureTest(v, 0.0, 1, p, {}) for v, p in ps.items()]  # the turntable's tests: the same selection
    assert [t.variable for t in failing_tests(tests, 0.02)] == ["image_position", "radius", "magnitude"]
    assert failing_tests([], 0.01) == []
