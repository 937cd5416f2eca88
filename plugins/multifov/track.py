"""The simulated track: which turntable angles, in which order, at what times (the one track generator).

The paper's protocol (docs/conventions.md §9) by default: per FOV a square grid of ±``half_width_deg``
in ``step_deg`` steps swept in a zig-zag by the outer and middle axes about the FOV's station, the inner
axis selecting the FOV. Options that make hidden effects observable (issue 5): ``inner_stations`` (k
inner-axis angles per FOV, 360°/k apart, each with the whole grid, outer/middle re-solved so that the
star stays on the boresight), ``order`` (``zigzag`` or ``shuffled`` within each FOV), ``revisits`` (that
many points of each FOV, spread over its sweep, measured again at its end). Every ``test_every``-th
point of a FOV (indices 4, 9, ... for 5) is a test point (0: none).

Times (s): each point takes ``move_s`` then ``frames_per_point`` exposures of ``frame_s``; switching to
the next FOV takes ``switch_s``.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from metrostand.errors import UserError
from metrostand.steps import MAX_GRID_POINTS

from . import rotations as rz
from .model import Observations

ORDERS = ("zigzag", "shuffled")


class TrackOptionsError(UserError, ValueError):
    """Track options that describe no track (or an absurdly large one)."""


@dataclass(frozen=True)
class TrackOptions:
    """The track of a simulated run (angles in deg, times in s); defaults: the paper's protocol."""

    half_width_deg: float = 4.0
    step_deg: float = 0.25
    inner_stations: int = 1
    order: str = "zigzag"
    revisits: int = 0
    test_every: int = 5
    frames_per_point: int = 30
    frame_s: float = 0.1
    move_s: float = 1.0
    switch_s: float = 60.0
    fovs: tuple[int, ...] | None = None  # FOV ids to visit, in the descriptor's order (None: all)

    def __post_init__(self) -> None:
        if self.order not in ORDERS:
            raise ValueError(f"track order must be one of {', '.join(ORDERS)}, got {self.order!r}")
        if self.inner_stations < 1 or self.revisits < 0 or self.frames_per_point < 1 or self.test_every < 0:
            raise TrackOptionsError(f"track needs inner_stations >= 1, revisits >= 0, frames_per_point >= 1, test_every >= 0: {self}")
        if not (np.isfinite(self.half_width_deg) and self.half_width_deg >= 0 and np.isfinite(self.step_deg) and self.step_deg > 0):
            raise TrackOptionsError(f"track needs a finite half width >= 0 and step > 0 deg, got {self.half_width_deg} and {self.step_deg}")
        side = 2 * round(self.half_width_deg / self.step_deg) + 1
        if side * side > MAX_GRID_POINTS:
            raise TrackOptionsError(f"a grid of half width {self.half_width_deg:g} deg in steps of {self.step_deg:g} deg has "
                                    f"{side * side:.3g} points per FOV, more than {MAX_GRID_POINTS:g}: check the half width and step")


@dataclass
class Track:
    """Points of a track: FOV ids, point indices within their FOV, angles (n, 3) deg (outer, middle, inner),
    frame times (n, frames_per_point) s, test flags."""

    fov: np.ndarray
    point: np.ndarray
    angles_deg: np.ndarray
    frame_t: np.ndarray
    test: np.ndarray

    def t0_fov(self) -> dict[int, float]:
        """Per FOV the time of its first frame (s)."""
        return {int(f): float(self.frame_t[self.fov == f, 0].min()) for f in np.unique(self.fov)}

    def frames(self) -> Observations:
        """One row per frame (no centroids)."""
        nf = self.frame_t.shape[1]
        rows = np.repeat(np.arange(len(self.fov)), nf)
        return Observations(self.fov[rows], self.angles_deg[rows], self.frame_t.ravel(), point=self.point[rows],
                            test=self.test[rows], t0_fov=self.t0_fov())


def zigzag_grid(half_width_deg: float = 4.0, step_deg: float = 0.25) -> np.ndarray:
    """Offsets (n, 2) deg (outer, middle) of a square grid swept row by row, alternating direction."""
    k = int(round(2 * half_width_deg / step_deg)) + 1
    ticks = np.linspace(-half_width_deg, half_width_deg, k)
    rows = [np.column_stack([np.full(k, a), ticks if i % 2 == 0 else ticks[::-1]]) for i, a in enumerate(ticks)]
    return np.concatenate(rows)


def station_centre(nominal_fov: dict[str, Any], offset_deg: float = 0.0) -> tuple[float, float, float]:
    """Outer, middle, inner angles (deg) putting a FOV's nominal boresight on a zenith star with the inner
    axis turned ``offset_deg`` from the paper's station (nominal chain; at offset 0: −pitch, 0, −yaw)."""
    yaw, pitch = np.deg2rad(nominal_fov.get("yaw_deg", 0.0)), np.deg2rad(nominal_fov.get("pitch_deg", 0.0))
    inner = -yaw + np.deg2rad(offset_deg)
    b = rz.rot(np.array([0.0, 0, 1]), inner) @ rz.fov_rotation(yaw, pitch, 0.0)[0].T @ np.array([0.0, 0, 1])
    # Rot(y, −θm) Rot(x, −θo) z = (−cos θo sin θm, sin θo, cos θo cos θm) = b
    return float(np.rad2deg(np.arcsin(b[1]))), float(np.rad2deg(np.arctan2(-b[0], b[2]))), float(np.rad2deg(inner))


def plan(nominal: dict[str, Any], opt: TrackOptions | None = None, seed: int = 0) -> Track:
    """The track of ``opt`` over the FOVs of a nominal block (``sensor.fovs`` with nominal yaw/pitch);
    ``seed`` draws the shuffled order."""
    opt = opt or TrackOptions()
    rng = np.random.default_rng(seed)
    grid = zigzag_grid(opt.half_width_deg, opt.step_deg)
    fovs = [f for f in nominal["sensor"]["fovs"] if opt.fovs is None or int(f["id"]) in opt.fovs]
    per_point = opt.move_s + opt.frames_per_point * opt.frame_s
    parts, t_next = [], 0.0
    for k, f in enumerate(fovs):
        ang = []
        for j in range(opt.inner_stations):
            o, m, i = station_centre(f, 360.0 * j / opt.inner_stations)
            ang.append(np.column_stack([o + grid[:, 0], m + grid[:, 1], np.full(len(grid), i)]))
        ang = np.concatenate(ang)
        if opt.order == "shuffled":
            ang = ang[rng.permutation(len(ang))]
        if opt.revisits:
            ang = np.concatenate([ang, ang[np.linspace(0, len(ang) - 1, opt.revisits).astype(int)]])
        if k:
            t_next += opt.switch_s
        starts = t_next + np.arange(len(ang)) * per_point + opt.move_s
        t_next = t_next + len(ang) * per_point
        parts.append((int(f["id"]), ang, starts[:, None] + opt.frame_s * np.arange(opt.frames_per_point)))
    fov = np.concatenate([np.full(len(a), fid) for fid, a, _ in parts])
    point = np.concatenate([np.arange(len(a)) for _, a, _ in parts])
    test = (point % opt.test_every == opt.test_every - 1) if opt.test_every else np.zeros(len(fov), bool)
    return Track(fov, point, np.concatenate([a for _, a, _ in parts]), np.concatenate([t for _, _, t in parts]), test)
