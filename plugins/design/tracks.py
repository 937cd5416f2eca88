"""Candidate stop-and-stare tracks: per FOV a square grid at one or more inner-axis stations, in an order.

A :class:`Candidate` names the grid (half width, points per side), the inner-axis stations (k angles
360°/k apart per FOV, outer/middle re-solved so that the nominal boresight sees the star:
:func:`..multifov.track.station_centre`), the order within each station (zig-zag, or shuffled so that
time and position decorrelate, which reveals drifts), the frames per point and the settle after each move
(s). Points whose star would fall within the a-priori edge margin of the image (:mod:`.margin`: k σ of where the
spot may lie, from what is not known before a calibration) at the nominal values are left out. Angles are deg (outer, middle, inner), the inner angle folded into [−180, 180).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np

from metrostand.plugins.multifov.model import MultiFovModel, Observations
from metrostand.plugins.multifov.protocols import fov_values
from metrostand.plugins.multifov.simulate import geometry_of
from metrostand.plugins.multifov.track import Track, station_centre, zigzag_grid

from .labtime import StandTiming
from .margin import DEFAULT, DISTORTION, APriori, EdgeMargin


@dataclass(frozen=True)
class Candidate:
    """A track family member (deg, s); ``frames`` per point."""

    half_width_deg: float = 4.0
    side: int = 33
    inner_stations: int = 1
    order: str = "zigzag"
    frames: int = 30
    settle_s: float = 0.5

    @property
    def step_deg(self) -> float:
        return 2.0 * self.half_width_deg / (self.side - 1)

    def with_frames(self, frames: int) -> Candidate:
        return replace(self, frames=int(frames))

    def to_json(self) -> dict[str, Any]:
        return {**asdict(self), "step_deg": self.step_deg}


PAPER = Candidate()  # the paper's protocol: 33 × 33 points of ±4°, one station, zig-zag, 30 frames, 0.5 s settle


def nominal_model(nominal: dict[str, Any]) -> tuple[MultiFovModel, np.ndarray]:
    """The model and parameter vector of a nominal block (what is known before a calibration)."""
    model = MultiFovModel(geometry_of(nominal))
    return model, model.vector(fovs={int(f["id"]): fov_values(f) for f in nominal["sensor"]["fovs"]})


def effect_point(nominal: dict[str, Any], prior: APriori = DEFAULT) -> tuple[MultiFovModel, np.ndarray]:
    """:func:`nominal_model` with each FOV's distortion the nominal block's, else the a-priori lens' (``prior``): the
    values the effects are tested at. At zero distortion a detector tilt is exactly a FOV rotation, focal length and
    principal point (its H is a rotation times an intrinsic matrix, docs/design.md), whatever its size and the track;
    it shows only through the distortion, which acts before it."""
    model, p = nominal_model(nominal)
    for f in nominal["sensor"]["fovs"]:
        for k in DISTORTION:
            p[model.layout.index[f"{k}[{int(f['id'])}]"]] = float(f.get(k, getattr(prior, k)))
    return model, p


def _wrap(a: np.ndarray) -> np.ndarray:
    return (np.asarray(a, float) + 180.0) % 360.0 - 180.0


@dataclass
class Layout:
    """The points of a candidate, per FOV in visiting order: FOV id, its station (3,) and its points (n_f, 3) deg."""

    fovs: list[int]
    stations: list[np.ndarray]
    points: list[np.ndarray]

    def angles(self) -> np.ndarray:
        return np.vstack(self.points)

    def fov(self) -> np.ndarray:
        return np.concatenate([np.full(len(p), f) for f, p in zip(self.fovs, self.points)])


def visible(margin: EdgeMargin, fid: int, angles: np.ndarray) -> np.ndarray:
    """Which rows of ``angles`` (n, 3) deg put FOV ``fid``'s star at least its a-priori margin
    (:meth:`.margin.EdgeMargin.px`) inside the image (the margin's model and values; one projection serves the spot
    and its margin)."""
    obs = Observations(np.full(len(angles), fid), angles, np.zeros(len(angles)))
    uv, jac = margin.model.predict(margin.p, obs, jac=True)
    m = margin.px(obs, jac)
    w, h = margin.model.geometry.image_size_px
    return np.all((uv >= m) & (uv <= np.array([w, h]) - m), axis=1)


def layout(nominal: dict[str, Any], cand: Candidate, seed: int = 0, prior: APriori = DEFAULT) -> Layout:
    """The visible points of ``cand`` for the FOVs of a nominal block (``seed`` draws the shuffled order)."""
    rng = np.random.default_rng(seed)
    margin = EdgeMargin(*nominal_model(nominal), prior)
    grid = zigzag_grid(cand.half_width_deg, cand.step_deg)
    out = Layout([], [], [])
    for f in nominal["sensor"]["fovs"]:
        fid = int(f["id"])
        parts = []
        for j in range(cand.inner_stations):
            o, m, i = station_centre(f, 360.0 * j / cand.inner_stations)
            pts = np.column_stack([o + grid[:, 0], m + grid[:, 1], np.full(len(grid), _wrap(i))])
            pts = pts[visible(margin, fid, pts)]
            parts.append(pts[rng.permutation(len(pts))] if cand.order == "shuffled" else pts)
        o, m, i = station_centre(f, 0.0)
        out.fovs.append(fid)
        out.stations.append(np.array([o, m, _wrap(i)]))
        out.points.append(np.vstack(parts))
    return out


def timed_track(lay: Layout, cand: Candidate, timing: StandTiming) -> tuple[Track, float]:
    """The :class:`~..multifov.track.Track` of a layout with the stand's times (frame starts at the frame
    period), and the total lab time (s)."""
    frames = [np.full(len(p), cand.frames) for p in lay.points]
    starts, total = timing.sequence(lay.stations, lay.points, frames, cand.settle_s)
    t0 = np.concatenate(starts)
    fov = lay.fov()
    point = np.concatenate([np.arange(len(p)) for p in lay.points])
    frame_t = t0[:, None] + timing.frame_period_s * np.arange(cand.frames)
    return Track(fov, point, lay.angles(), frame_t, np.zeros(len(fov), bool)), total
