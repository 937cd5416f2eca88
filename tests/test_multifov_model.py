"""The shared model: analytic Jacobian vs central differences, closed-form vs tangent chain, back-projection."""
from __future__ import annotations

import numpy as np
import pytest

from metrostand.plugins.multifov import protocols
from metrostand.plugins.multifov.track import TrackOptions, plan
from metrostand.plugins.multifov.model import MultiFovModel, Observations
from metrostand.plugins.multifov.simulate import geometry_of, truth_model


def _problem(name: str, step: float = 1.0):
    nominal, truth = protocols.builtin(name)
    model, p = truth_model(geometry_of(nominal), truth)
    tr = plan(nominal, TrackOptions(step_deg=step))
    return model, p, Observations(tr.fov, tr.angles_deg, np.zeros(len(tr.fov)), point=tr.point)


@pytest.mark.parametrize("name", ["paper3", "dual"])
def test_jacobian_matches_central_differences(name):
    model, p, obs = _problem(name)
    _, J = model.predict(p, obs, jac=True)
    scale = model.layout.scales()
    for i, key in enumerate(model.layout.keys):
        h = scale[i] * 1e-2
        a, b = p.copy(), p.copy()
        a[i] += h
        b[i] -= h
        fd = (model.predict(a, obs)[0] - model.predict(b, obs)[0]) / (2 * h)
        err = np.max(np.abs(fd - J[:, :, i])) / np.max(np.abs(J[:, :, i]))
        assert err < 1e-6, f"{key}: relative error {err:.2e}"


@pytest.mark.parametrize("name", ["paper3", "dual"])
def test_closed_form_chain_equals_tangent_chain(name):
    model, p, obs = _problem(name)
    uv, J = model.predict(p, obs, jac=True)
    general = MultiFovModel(model.geometry, closed_form=False)
    uv2, J2 = general.predict(p, obs, jac=True)
    assert np.max(np.abs(uv - uv2)) < 1e-9
    assert np.max(np.abs(J - J2)) <= 1e-12 * np.max(np.abs(J))


def test_backprojection_inverts_the_camera():
    model, p, obs = _problem("paper3", step=2.0)
    uv, _ = model.predict(p, obs)
    star = model.star_direction(p)
    from metrostand.plugins.multifov.calibration import table_vectors

    for fid in model.geometry.fov_ids:
        sel = obs.fov == fid
        w = model.backproject(p, fid, uv[sel])
        want = table_vectors(model, obs.angles_deg[sel], star) @ model.fov_rotation(p, fid).T
        assert np.max(np.abs(w - want)) < 1e-12


def test_rows_in_any_order_give_the_same_prediction():
    model, p, obs = _problem("paper3", step=2.0)
    perm = np.random.default_rng(0).permutation(len(obs))
    uv, J = model.predict(p, obs, jac=True)
    uvp, Jp = model.predict(p, obs.subset(perm), jac=True)
    assert np.array_equal(uvp, uv[perm]) and np.allclose(Jp, J[perm], rtol=0, atol=1e-12 * np.abs(J).max())


def test_backprojection_of_a_subset_keeps_the_data_sets_t0():
    from metrostand.plugins.effects.focal_drift import FocalDrift

    nominal, truth = protocols.builtin("dual")
    model, p = truth_model(geometry_of(nominal), truth, [FocalDrift(kappa=1e-5)])
    p = FocalDrift(kappa=1e-5).inject(model.layout, p)
    tr = plan(nominal, TrackOptions(step_deg=2.0, frames_per_point=1))
    obs = tr.frames()
    obs.uv_px = model.predict(p, obs)[0]
    rows = np.flatnonzero(obs.fov == 2)[10:]  # a later part of FOV 2's sweep
    t0 = obs.t0(2, np.flatnonzero(obs.fov == 2))
    whole = model.backproject(p, 2, obs.uv_px[obs.fov == 2], obs.t_s[obs.fov == 2])[10:]
    part = model.backproject(p, 2, obs.uv_px[rows], obs.t_s[rows], t0)
    assert np.max(np.abs(part - whole)) < 1e-14
    shifted = model.backproject(p, 2, obs.uv_px[rows], obs.t_s[rows])  # t0 = earliest time passed
    assert np.max(np.abs(shifted - whole)) > 1e-7


def test_track_options():
    nominal, _ = protocols.builtin("paper3")
    base = plan(nominal, TrackOptions(step_deg=1.0))
    n = len(base.fov) // 3
    assert n == 81 and np.array_equal(base.test, base.point % 5 == 4)
    assert np.allclose(base.angles_deg[:3], [[26.0, -4.0, 0.0], [26.0, -3.0, 0.0], [26.0, -2.0, 0.0]])  # station −pitch, 0, −yaw
    tr = plan(nominal, TrackOptions(step_deg=1.0, inner_stations=2, order="shuffled", revisits=4), seed=3)
    one = tr.fov == 2
    assert one.sum() == 2 * n + 4 and np.allclose(sorted(set(np.round(tr.angles_deg[one, 2], 9))), [-120.0, 60.0])
    assert not np.array_equal(tr.angles_deg[one][:n], base.angles_deg[base.fov == 2])
    assert np.array_equal(tr.angles_deg[one][-4:], tr.angles_deg[one][np.linspace(0, 2 * n - 1, 4).astype(int)])
    assert np.all(np.diff(tr.frame_t.ravel()) > 0)
    # each station puts a zenith star near FOV 2's boresight
    model, p = truth_model(geometry_of(nominal), protocols.builtin("paper3")[1])
    centre = Observations(tr.fov, tr.angles_deg, tr.frame_t[:, 0])
    uv = model.predict(p, centre)[0]
    assert np.all(np.abs(uv - 1024) < 1024)
