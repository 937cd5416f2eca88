"""Each catalogue effect changes the prediction exactly as docs/conventions.md §8 defines it."""
from __future__ import annotations

import numpy as np
import pytest

from metrostand.plugins.diagnosis import scenarios as sc
from metrostand.plugins.effects.encoder_periodic_error import normalise
from metrostand.plugins.multifov import rotations as rz
from metrostand.plugins.multifov.model import Geometry, MultiFovModel, Observations

SMALL = sc.TrackOptions(half_width_deg=4.0, step_deg=1.0, inner_stations=2, frames_per_point=1)


def _with(eid: str, geometry: str = "paper3", **values):
    scen = sc.simulate(geometry, [{"id": eid, **values}], track_options=SMALL, sigma_px=0.0)
    base = MultiFovModel(scen.geometry)
    q = scen.p_true[[scen.truth_model.layout.index[k] for k in base.layout.keys]]
    return scen, base, q, scen.truth_model.predict(scen.p_true, scen.obs)[0]


def test_axis_nonorthogonality_tilts_the_axes_as_specified() -> None:
    eo, em = 2e-4, -3e-4
    scen, base, q, uv = _with("axis_nonorthogonality", eps_om=eo, eps_mi=em)
    g = scen.geometry
    axes = np.array([[1, 0, 0], [np.sin(eo), np.cos(eo), 0], [0, np.sin(em), np.cos(em)]])
    tilted = MultiFovModel(Geometry(g.pixel_pitch_mm, g.image_size_px, g.fov_ids, axes, g.star_ref))
    assert np.abs(uv - tilted.predict(q, scen.obs)[0]).max() < 1e-9


def test_encoder_error_perturbs_the_reported_angle() -> None:
    amp, period, phase = 3e-5, 2.5, 1.1
    scen, base, q, uv = _with("encoder_periodic_error", axis="outer", period_deg=period, amplitude=amp, phase=phase)
    ang = scen.obs.angles_deg.copy()
    ang[:, 0] += np.rad2deg(amp * np.sin(2 * np.pi * ang[:, 0] / period + phase))
    moved = Observations(scen.obs.fov, ang, scen.obs.t_s, t0_fov=scen.obs.t0_fov)
    assert np.abs(uv - base.predict(q, moved)[0]).max() < 1e-9
    assert normalise(-amp, phase) == pytest.approx((amp, phase - np.pi))


def test_q3_adds_the_sixth_order_radial_term() -> None:
    q3 = {1: 3e-9, 2: -2e-9, 3: 1e-9}
    scen, base, q, _ = _with("radial_distortion_high_order", q3=q3)
    li = base.layout.index
    p = scen.p_true.copy()
    for k in ("q1", "q2", "p1", "p2"):  # without the base distortion x_r is (uv − pp)·s
        for f in scen.geometry.fov_ids:
            p[scen.truth_model.layout.index[f"{k}[{f}]"]] = q[li[f"{k}[{f}]"]] = 0.0
    uv = scen.truth_model.predict(p, scen.obs)[0]
    uv0 = base.predict(q, scen.obs)[0]
    s = scen.geometry.pixel_pitch_mm
    for f in scen.geometry.fov_ids:
        rows = scen.obs.fov == f
        xr = (uv0[rows] - [q[li[f"x0[{f}]"]], q[li[f"y0[{f}]"]]]) * s
        r6 = np.sum(xr**2, 1) ** 3
        assert np.abs(uv[rows] - uv0[rows] - q3[f] * xr * r6[:, None] / s).max() < 1e-9


@pytest.mark.parametrize("seed", range(3))
def test_detector_tilt_matches_opencv_tilted_model(seed: int) -> None:
    import cv2

    rng = np.random.default_rng(seed)
    tx, ty = rng.uniform(-0.02, 0.02, 2)
    scen, base, q, uv = _with("detector_tilt", tau_x=tx, tau_y=ty)
    g, li = scen.geometry, base.layout.index
    v = base.star_direction(q)
    for f in g.fov_ids:
        rows = scen.obs.fov == f
        th = np.deg2rad(scen.obs.angles_deg[rows])
        R = rz.rot(g.axes[0], th[:, 0]) @ rz.rot(g.axes[1], th[:, 1]) @ rz.rot(g.axes[2], th[:, 2])
        w = np.einsum("ij,nkj,k->ni", base.fov_rotation(q, f), R, v)
        pts = np.column_stack([-w[:, 0] / w[:, 2], -w[:, 1] / w[:, 2], np.ones(len(w))])  # x_r / f
        fm, s = q[li[f"f[{f}]"]], g.pixel_pitch_mm
        K = np.array([[fm / s, 0, q[li[f"x0[{f}]"]]], [0, fm / s, q[li[f"y0[{f}]"]]], [0, 0, 1]])
        q1, q2, p1, p2 = (q[li[f"{k}[{f}]"]] for k in ("q1", "q2", "p1", "p2"))
        dist = np.array([q1 * fm**2, q2 * fm**4, p2 * fm, p1 * fm, 0, 0, 0, 0, 0, 0, 0, 0, tx, ty])
        cv_uv = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), K, dist)[0][:, 0]
        assert np.abs(uv[rows] - cv_uv).max() < 1e-6


def test_pixel_phase_is_an_s_curve_in_the_subpixel_position() -> None:
    scen, base, q, uv = _with("centroid_pixel_phase", amp_u=0.02, amp_v=-0.01)
    uv0 = base.predict(q, scen.obs)[0]
    assert np.abs(uv - uv0 - np.array([0.02, -0.01]) * np.sin(2 * np.pi * (uv0 % 1.0))).max() < 1e-9


def test_focal_drift_is_linear_from_each_fovs_first_frame() -> None:
    kappa = {1: 5e-7, 2: -4e-7, 3: 3e-7}
    scen, base, q, uv = _with("focal_drift", kappa=kappa)
    obs = scen.obs
    for i in np.flatnonzero(obs.point % 7 == 0):
        f = int(obs.fov[i])
        qi = q.copy()
        qi[base.layout.index[f"f[{f}]"]] += kappa[f] * (obs.t_s[i] - obs.t0_fov[f])
        assert np.abs(base.predict(qi, obs.subset(np.arange(len(obs)) == i))[0] - uv[i]).max() < 1e-9


@pytest.mark.parametrize("geometry", ["paper3", "dual"])
def test_star_drift_moves_alpha_and_beta_linearly(geometry: str) -> None:
    ar, br = 3e-9, -2e-9
    scen, base, q, uv = _with("star_simulator_drift", geometry, alpha_rate=ar, beta_rate=br)
    alpha, beta = rz.star_angles(base.star_direction(q))
    obs = scen.obs
    for i in np.flatnonzero(obs.point % 7 == 0):
        t = obs.t_s[i]
        qi = base.vector(alpha + ar * t, beta + br * t, fovs={f: base.fov_values(q, f) for f in scen.geometry.fov_ids})
        assert np.abs(base.predict(qi, obs.subset(np.arange(len(obs)) == i))[0] - uv[i]).max() < 1e-8


def test_star_drift_at_the_exact_zenith_is_finite_and_alpha_rate_does_nothing() -> None:
    for beta_rate in (0.0, 1e-9):
        scen, base, q, _ = _with("star_simulator_drift", "dual", alpha_rate=0.0, beta_rate=beta_rate)
        m, p = scen.truth_model, scen.p_true.copy()
        p[m.layout.index["star_xi"]] = p[m.layout.index["star_eta"]] = 0.0  # star exactly at the zenith
        uv, J = m.predict(p, scen.obs, jac=True)
        assert np.isfinite(uv).all() and np.isfinite(J).all()
    scen, base, q, _ = _with("star_simulator_drift", "dual", alpha_rate=0.0, beta_rate=0.0)
    m, p = scen.truth_model, scen.p_true.copy()
    p[m.layout.index["star_xi"]] = p[m.layout.index["star_eta"]] = 0.0
    _, J = m.predict(p, scen.obs, jac=True)
    assert np.abs(J[:, :, m.layout.index["star_simulator_drift.alpha_rate"]]).max() < 1e-6  # vs ~1e5 px per rad/s off the zenith
    assert scen.effects[0].fit_keys(m.layout, scen.geometry) == ["star_simulator_drift.beta_rate"]


def test_outliers_hit_the_stated_share_of_frames_with_the_stated_size() -> None:
    scen = sc.simulate("paper3", [{"id": "outliers", "fraction": 0.05, "magnitude_px": 4.0, "seed": 3}],
                       track_options=sc.TrackOptions(step_deg=0.5, frames_per_point=10), sigma_px=0.0, with_frames=True)
    fr = scen.frames
    base = MultiFovModel(scen.geometry)
    err = np.linalg.norm(scen.truth_model.predict(scen.p_true, fr)[0] - base.predict(scen.p_true, fr)[0], axis=1)
    hit = err > 1e-6
    assert np.allclose(err[hit], 4.0)
    assert abs(hit.mean() - 0.05) < 0.01
