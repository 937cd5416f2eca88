"""Simulated data sets with hidden catalogue effects, and the track options that reveal them (issue 5 item 4).

Centroids come from :meth:`MultiFovModel.predict` with the hidden effects as :class:`Effect` objects
(no separate simulator). The track is the paper's (``protocols.protocol_angles``) with options:
``inner_stations`` (inner-axis angles per FOV, 360°/k apart, each with the whole grid),
``order`` (``zigzag`` or ``shuffled`` within each FOV), ``revisits`` (the first points of each FOV
measured again at the end of its sweep), ``test_every`` (every k-th point is a test point).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Iterable, Sequence

import numpy as np

from metrostand.plugins.multifov import protocols, rotations as rz
from metrostand.plugins.multifov.simulate import geometry_of
from metrostand.plugins.multifov.model import Effect, Geometry, MultiFovModel, Observations


@dataclass
class TrackOptions:
    """The track of a simulated run (angles in deg, times in s)."""

    half_width_deg: float = 4.0
    step_deg: float = 0.25
    inner_stations: int = 1
    order: str = "zigzag"  # or "shuffled"
    revisits: int = 0
    test_every: int = 5
    frames_per_point: int = 30
    frame_s: float = 0.1
    move_s: float = 1.0
    switch_s: float = 60.0


@dataclass
class Scenario:
    """A simulated data set: what a diagnosis sees (geometry, nominal start, observations) and the truth."""

    geometry: Geometry
    nominal: dict[str, Any]  # the descriptor's nominal blocks (file units)
    nominal_values: dict[int, dict[str, float]]  # per FOV, model units: the start of a fit
    truth_model: MultiFovModel
    p_true: np.ndarray
    obs: Observations  # per point, averaged, with sigma_px of the mean
    sigma_px: float
    effects: list[Effect] = field(default_factory=list)
    frames: Observations | None = None  # per frame, when asked for


def station_centre(nominal_fov: dict[str, Any], offset_deg: float) -> tuple[float, float, float]:
    """Outer, middle, inner angles (deg) putting a FOV's nominal boresight on a zenith star with the inner
    axis turned ``offset_deg`` from the paper's station (nominal chain)."""
    yaw, pitch = np.deg2rad(nominal_fov.get("yaw_deg", 0.0)), np.deg2rad(nominal_fov.get("pitch_deg", 0.0))
    inner = -yaw + np.deg2rad(offset_deg)
    b = rz.rot(np.array([0.0, 0, 1]), inner) @ rz.fov_rotation(yaw, pitch, 0.0)[0].T @ np.array([0.0, 0, 1])
    # Rot(y, −θm) Rot(x, −θo) z = (−cos θo sin θm, sin θo, cos θo cos θm) = b
    return float(np.rad2deg(np.arcsin(b[1]))), float(np.rad2deg(np.arctan2(-b[0], b[2]))), float(np.rad2deg(inner))


def track(nominal: dict[str, Any], opt: TrackOptions, rng: np.random.Generator) -> tuple[Observations, np.ndarray]:
    """Points of the track (no centroids) and, per point, its frame times (n, frames_per_point)."""
    grid = protocols.zigzag_grid(opt.half_width_deg, opt.step_deg)
    fov_rows, t_now = [], 0.0
    frame_t = []
    for k, f in enumerate(nominal["sensor"]["fovs"]):
        ang = []
        for j in range(max(1, opt.inner_stations)):
            o, m, i = station_centre(f, 360.0 * j / max(1, opt.inner_stations))
            ang.append(np.column_stack([o + grid[:, 0], m + grid[:, 1], np.full(len(grid), i)]))
        ang = np.concatenate(ang)
        if opt.order == "shuffled":
            ang = ang[rng.permutation(len(ang))]
        elif opt.order != "zigzag":
            raise ValueError(f"track order must be 'zigzag' or 'shuffled', got {opt.order!r}")
        if opt.revisits:
            ang = np.concatenate([ang, ang[np.linspace(0, len(ang) - 1, opt.revisits).astype(int)]])
        n = len(ang)
        if k:
            t_now += opt.switch_s
        starts = t_now + np.arange(n) * (opt.move_s + opt.frames_per_point * opt.frame_s) + opt.move_s
        t_now = starts[-1] + opt.frames_per_point * opt.frame_s
        frame_t.append(starts[:, None] + opt.frame_s * np.arange(opt.frames_per_point))
        fov_rows.append((int(f["id"]), ang))
    fov = np.concatenate([np.full(len(a), fid) for fid, a in fov_rows])
    point = np.concatenate([np.arange(len(a)) for _, a in fov_rows])
    angles = np.concatenate([a for _, a in fov_rows])
    frame_t = np.concatenate(frame_t)
    test = (point % opt.test_every == opt.test_every - 1) if opt.test_every else np.zeros(len(fov), bool)
    obs = Observations(fov, angles, frame_t.mean(1), point=point, test=test, t0_fov=_t0(fov, frame_t[:, 0]))
    return obs, frame_t


def _t0(fov: np.ndarray, t: np.ndarray) -> dict[int, float]:
    return {int(f): float(t[fov == f].min()) for f in np.unique(fov)}


def build_effects(effects: Iterable[Effect | dict[str, Any]]) -> list[Effect]:
    """Effect objects from settings mappings ``{id: ..., <settings and values>}`` (through the registry)."""
    from metrostand.registry import default_registry

    out = []
    for e in effects:
        if isinstance(e, Effect):
            out.append(e)
        else:
            e = dict(e)
            out.append(default_registry().model_extension(str(e.pop("id"))).factory(**e))
    return out


def simulate(geometry_name: str = "paper3", effects: Sequence[Effect | dict[str, Any]] = (), *,
             track_options: TrackOptions | None = None, sigma_px: float = 0.05, seed: int = 0,
             with_frames: bool = False, known_sigma: bool = True) -> Scenario:
    """A simulated data set of a built-in sensor (``paper3``, ``dual``) with hidden effects.

    Frames are simulated one by one (time-dependent and per-frame effects act per frame) and averaged
    per point; without ``with_frames`` only the averages are kept. ``known_sigma`` False leaves the
    descriptor's ``centroid_sigma_px`` out (the diagnosis then estimates it from the frame scatter).
    """
    rng = np.random.default_rng(seed)
    opt = track_options or TrackOptions()
    nominal, truth = protocols.builtin(geometry_name)
    if not known_sigma:
        nominal.pop("centroid_sigma_px", None)
    geometry = geometry_of(nominal)
    effs = build_effects(effects)
    model = MultiFovModel(geometry, effs)
    p = model.vector(np.deg2rad(truth["alpha_deg"]), np.deg2rad(truth["beta_deg"]), fovs=protocols.truth_fov_values(truth))
    for e in effs:
        if hasattr(e, "inject"):
            p = e.inject(model.layout, p)
    pts, frame_t = track(nominal, opt, rng)
    nf = frame_t.shape[1]
    rows = np.repeat(np.arange(len(pts)), nf)
    frames = Observations(pts.fov[rows], pts.angles_deg[rows], frame_t.ravel(), point=pts.point[rows],
                          test=pts.test[rows], t0_fov=pts.t0_fov)
    uv, _ = model.predict(p, frames)
    uv = uv + rng.normal(0.0, sigma_px, uv.shape)
    frames.uv_px, frames.sigma_px = uv, np.full(len(frames), sigma_px)
    pts.uv_px = uv.reshape(len(pts), nf, 2).mean(1)
    pts.sigma_px = np.full(len(pts), sigma_px / np.sqrt(nf))
    start = {int(f["id"]): protocols.fov_values(f) for f in nominal["sensor"]["fovs"]}
    return Scenario(geometry, nominal, start, model, p, pts, sigma_px, effs,
                    frames if with_frames else None)
