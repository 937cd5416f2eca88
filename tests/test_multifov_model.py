"""The shared model: analytic Jacobian vs central differences, closed-form vs tangent chain, back-projection."""
from __future__ import annotations

import numpy as np
import pytest

from metrostand.plugins.multifov import protocols
from metrostand.plugins.multifov.model import MultiFovModel, Observations
from metrostand.plugins.multifov.simulate import geometry_of, truth_model


def _problem(name: str, step: float = 1.0):
    nominal, truth = protocols.builtin(name)
    model, p = truth_model(geometry_of(nominal), truth)
    fid, pidx, ang = protocols.protocol_angles(nominal, step_deg=step)
    return model, p, Observations(fid, ang, np.zeros(len(fid)), point=pidx)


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
    general = MultiFovModel(model.geometry)
    general._fast = False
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
