"""Every catalogue effect: analytic tangent = central finite differences through model.predict."""
from __future__ import annotations

import numpy as np
import pytest

from metrostand.plugins.diagnosis import scenarios as sc
from metrostand.plugins.effects import extensions
from metrostand.plugins.multifov.model import MultiFovModel

SMALL = sc.TrackOptions(half_width_deg=4.0, step_deg=1.0, inner_stations=2, frames_per_point=1)
VALUES = {
    "axis_nonorthogonality": {"eps_om": 3e-4, "eps_mi": -2e-4},
    "encoder_periodic_error": {"axis": "middle", "period_deg": 3.0, "amplitude": 2e-5, "phase": 0.7},
    "radial_distortion_high_order": {"q3": {1: 4e-9, 2: -3e-9, 3: 2e-9}},
    "detector_tilt": {"tau_x": 4e-3, "tau_y": -3e-3},
    "centroid_pixel_phase": {"amp_u": 0.03, "amp_v": -0.02},
    "focal_drift": {"kappa": {1: 5e-7, 2: -4e-7, 3: 3e-7}},
    "star_simulator_drift": {"alpha_rate": 2e-8, "beta_rate": -3e-8},
    "outliers": {"fraction": 0.2, "magnitude_px": 2.0},
}
IDS = [e.id for e in extensions()]


def test_catalogue_is_complete_and_registered() -> None:
    from metrostand.registry import Registry

    reg = Registry()
    assert set(IDS) == set(VALUES)
    for eid in IDS:
        assert reg.model_extension(eid).factory(**VALUES[eid]).id == eid


def test_unknown_setting_is_named() -> None:
    ext = {e.id: e for e in extensions()}
    with pytest.raises(ValueError, match="encoder_periodic_error: unknown setting.*perod_deg"):
        ext["encoder_periodic_error"].factory(perod_deg=2.0)


def _case(eid: str, geometry: str = "paper3"):
    scen = sc.simulate(geometry, [{"id": eid, **VALUES[eid]}], track_options=SMALL, sigma_px=0.0)
    return scen.truth_model, scen.p_true, scen.obs


@pytest.mark.parametrize("eid", IDS)
@pytest.mark.parametrize("geometry", ["paper3", "dual"])
def test_tangent_matches_central_differences(eid: str, geometry: str) -> None:
    model, p, obs = _case(eid, geometry)
    _, J = model.predict(p, obs, jac=True)
    err = np.full(model.layout.size, np.inf)
    for rel in (1e-3, 1e-1):  # the best of two steps: round-off (tiny effects) vs curvature (pixel phase)
        fd = np.empty_like(J)
        for k, h in enumerate(model.layout.scales() * rel):
            dp = np.zeros_like(p)
            dp[k] = h
            fd[:, :, k] = (model.predict(p + dp, obs)[0] - model.predict(p - dp, obs)[0]) / (2 * h)
        scale = np.abs(fd).max(axis=(0, 1)) + 1e-9
        err = np.minimum(err, np.abs(J - fd).max(axis=(0, 1)) / scale)
    worst = int(np.argmax(err))
    assert err[worst] < 2e-5, f"{model.layout.keys[worst]}: relative tangent error {err[worst]:.2e}"


@pytest.mark.parametrize("eid", [e for e in IDS if e != "outliers"])
def test_effect_changes_the_prediction(eid: str) -> None:
    model, p, obs = _case(eid)
    base = MultiFovModel(model.geometry)
    keys = base.layout.keys
    q = p[[model.layout.index[k] for k in keys]]
    diff = np.abs(model.predict(p, obs)[0] - base.predict(q, obs)[0]).max()
    assert diff > 1e-3
