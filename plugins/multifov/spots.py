"""Star centroids as a generic reading channel: the multi-FOV plugin's data in the engine's readings.

A star sensor's capture returns :class:`~metrostand.readings.Reading` blocks with one ragged channel
``spots``: per frame one row ``[fov, u_px, v_px, sigma_px]`` for each star centroid (FOV id, image
coordinates in px, docs/conventions.md §5, §10; ``sigma_px`` NaN when the sensor does not know it). Run
logs written before generic readings hold the same rows (three columns when no sigma was known).
A point's FOV is its ``fov`` tag (set by the ``select_fov`` step).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from metrostand.readings import Channel, Reading

SPOTS = Channel("spots", "<f8", (None, 4), "px", ("fov", "u_px", "v_px", "sigma_px"),
                "star centroids per frame: FOV id, image coordinates (px), 1-sigma (px, NaN: unknown)")


@dataclass
class Spot:
    """One star centroid in one FOV's image (pixels); ``sigma_px`` when the sensor knows it."""

    fov: int
    u_px: float
    v_px: float
    sigma_px: float | None = None
    flux: float | None = None


@dataclass
class StarFrame:
    """One exposure of a star sensor: its time (s), frame counter and centroids (what drivers assemble)."""

    t_s: float
    counter: int
    spots: list[Spot] = field(default_factory=list)
    meta: dict[str, Any] = field(default_factory=dict)


def to_reading(frames: Sequence[StarFrame]) -> Reading:
    """Frames as one block of the ``spots`` channel."""
    rows = [np.array([[s.fov, s.u_px, s.v_px, np.nan if s.sigma_px is None else s.sigma_px] for s in f.spots],
                     dtype=np.float64).reshape(-1, 4) for f in frames]
    return Reading(np.array([f.t_s for f in frames], dtype=np.float64), {SPOTS.name: rows},
                   np.array([f.counter for f in frames], dtype=np.int64))


def frames_of(readings: Sequence[Reading]) -> list[StarFrame]:
    """The frames of readings that carry ``spots`` (any number of columns from three)."""
    out = []
    for r in readings:
        rows = r.values.get(SPOTS.name)
        if rows is None:
            continue
        counter = r.counter if r.counter is not None else np.zeros(len(r), np.int64)
        for t, c, a in zip(r.t_s.tolist(), counter.tolist(), rows):
            spots = [Spot(int(row[0]), float(row[1]), float(row[2]),
                          None if len(row) < 4 or np.isnan(row[3]) else float(row[3])) for row in a]
            out.append(StarFrame(t, c, spots))
    return out


def fov_of(point: Any) -> int | None:
    """The FOV a point was taken in (its ``fov`` tag), None outside ``select_fov``."""
    return point.tags.get("fov")


def point_uv(point: Any, fov: int | None = None) -> np.ndarray:
    """Centroids ``(n, 2)`` (px) of FOV ``fov`` (default: the point's FOV) in the point's frames, frame order."""
    want = fov_of(point) if fov is None else fov
    rows = [a[a[:, 0] == want, 1:3] for r in point.readings for a in r.values.get(SPOTS.name, [])]
    return np.concatenate(rows).reshape(-1, 2) if rows else np.empty((0, 2))
