"""The information bound of swept tracks: the fewest frames any track swept along a fine pool of lines could need.

The relaxation of :mod:`.bound`, over lines instead of points: every line of :func:`line_pool` (along outer and
along middle, 9 a raster, at 6 inner-axis stations, each cut to the image), a frame of a line taken at one of its
points evenly (its information the mean of its samples', :data:`SAMPLE_DEG` apart; a real sweep's frames at a
constant rate are spread so), whatever share of the frames each line gets, at rest (no smear: a real sweep's σ
only grows with it). The certified N*_lines × frame period is the least exposure time of any track made of those
lines, whatever its rates, passes and order; when it exceeds the stop-and-stare design's lab time, no such swept
track can beat it.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from metrostand.plugins.multifov.model import Observations

from .bound import bound_on
from .margin import DEFAULT, APriori
from .sweeps import WIDTH_STEP_DEG, SweepCandidate, SweepLayout, field_half_width, sweep_layout
from .tracks import nominal_model

LINE_POOL_LINES, LINE_POOL_STATIONS = 9, 6  # the pool's lines per raster and inner-axis stations
SAMPLE_DEG = 0.25


def line_pool_rasters(nominal: dict[str, Any], prior: APriori = DEFAULT) -> list[SweepCandidate]:
    """The pool's rasters, along outer and along middle: one :data:`.sweeps.WIDTH_STEP_DEG` wider than the widest
    raster the search tries (:func:`.search.sweep_half_widths` of the usable field of ``prior``'s edge margin), so that
    its lines reach as far out as any candidate's (4.75° at the default margin)."""
    from .search import sweep_half_widths

    half = max(sweep_half_widths(field_half_width(nominal, prior))) + WIDTH_STEP_DEG
    return [SweepCandidate(axis, half, LINE_POOL_LINES, LINE_POOL_STATIONS) for axis in ("outer", "middle")]


def line_pool(nominal: dict[str, Any], prior: APriori = DEFAULT) -> list[SweepLayout]:
    """The pool's rasters (:func:`line_pool_rasters`) for the FOVs of a nominal block (cut to the edge margin of ``prior``)."""
    return [sweep_layout(nominal, c, prior) for c in line_pool_rasters(nominal, prior)]


def sweep_bound(nominal: dict[str, Any], sigma_px: float, targets: dict[str, float], frame_period_s: float,
                rounds: int = 25, inner: int = 60, prior: APriori = DEFAULT) -> dict[str, Any]:
    """The swept tracks' bound for ``targets`` (σ per quantity, model units) with ``sigma_px`` per frame: certified
    least frames, the best continuous line design's frames, the least exposure time (s), lines in the pool and
    holding 99 % of that design's frames."""
    model, p = nominal_model(nominal)
    fov, ang, group = [], [], []
    for lay in line_pool(nominal, prior):
        for fid, starts, axis, ends in zip(lay.fovs, lay.starts, lay.axis, lay.ends):
            for s, j, e in zip(starts, axis, ends):
                t = np.linspace(0.0, 1.0, max(2, int(abs(e - s[j]) / SAMPLE_DEG) + 1))
                a = np.tile(s, (len(t), 1))
                a[:, j] = s[j] + t * (e - s[j])
                fov.append(np.full(len(t), fid))
                ang.append(a)
                group.append(np.full(len(t), len(group)))
    fov = np.concatenate(fov)
    obs = Observations(fov, np.vstack(ang), np.zeros(len(fov)))
    lower, upper, xi, support = bound_on(model, p, obs, np.concatenate(group), sigma_px, targets, rounds, inner)
    return {"frames_lower": lower, "frames_design": upper, "seconds_lower": lower * frame_period_s, "lines": len(xi),
            "support": support, "rounds": rounds}
