"""The relaxation's design made a track: the bound's continuous allocation of frames, rounded up to whole chunks.

The best continuous design of :mod:`.bound` puts its frames on few points (corners and edges of the image
at several inner-axis stations). Each point of its support gets ⌈share·N/chunk⌉ chunks of ``chunk`` frames;
per FOV and station the points are visited in cycles, one chunk each per cycle while it has chunks left
(revisits: time and position decorrelate, which reveals the drifts), in zig-zag order within a cycle.
N starts at the continuous design's frame count and is raised until the rounded track meets the σ targets
and every effect's significance (a rounded allocation holds at least the continuous one's information on
its support, but the dropped 1 % of points and the effects may ask for more).

The bound's design serves the σ targets only: it puts nothing at the middle radii that tell r⁶ from r² and
r⁴ distortion. :data:`COMPLEMENTS` are small grids (one chunk a point, after the allocated points of each
FOV) that may reveal such effects more cheaply than more allocated frames; the cheapest feasible mix wins.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from .bound import Bound
from .margin import DEFAULT, APriori
from .tracks import Candidate, Layout, layout

CHUNK_FRAMES = 100  # 10 s at 10 Hz: the settle after a revisit's move costs 5 % of a chunk
SUPPORT_SHARE = 0.99
COMPLEMENTS = (None, Candidate(4.75, 5, 1), Candidate(4.75, 5, 2), Candidate(4.5, 7, 1), Candidate(4.75, 5, 4))


@dataclass(frozen=True)
class Allocation:
    """A rounded allocation: ``total_frames`` aimed at, in chunks of ``frames`` frames, ``settle_s`` after each move."""

    total_frames: int
    frames: int = CHUNK_FRAMES
    settle_s: float = 0.5
    kind: str = "allocated"
    complement: Candidate | None = None  # a grid of one chunk a point visited after the allocated points

    def to_json(self) -> dict[str, Any]:
        out = asdict(self)
        out["complement"] = None if self.complement is None else self.complement.with_frames(self.frames).to_json()
        return out


def allocated_layout(bound: Bound, alloc: Allocation) -> Layout:
    """The chunks of ``alloc`` on the support of the bound's design, per FOV in its visiting order."""
    pool, shares = bound.pool, bound.shares
    order = np.argsort(shares)[::-1]
    keep = order[: int(np.searchsorted(np.cumsum(shares[order]), SUPPORT_SHARE) + 1)]
    chunks = np.zeros(len(shares), int)
    chunks[keep] = np.ceil(shares[keep] / shares[keep].sum() * alloc.total_frames / alloc.frames).astype(int)
    angles, fov = pool.angles(), pool.fov()
    out = Layout([], [], [])
    for fid, station in zip(pool.fovs, pool.stations):
        mine = np.flatnonzero((fov == fid) & (chunks > 0))
        parts = []
        for inner in dict.fromkeys(np.round(angles[mine, 2], 6)):
            at = mine[np.round(angles[mine, 2], 6) == inner]
            at = at[np.lexsort((angles[at, 1], angles[at, 0]))]
            for c in range(int(chunks[at].max())):
                cyc = at[chunks[at] > c]
                parts.append(angles[cyc] if c % 2 == 0 else angles[cyc[::-1]])
        out.fovs.append(fid)
        out.stations.append(station)
        out.points.append(np.vstack(parts) if parts else np.zeros((0, 3)))
    return out


def with_complement(lay: Layout, nominal: dict[str, Any], grid: Candidate | None, prior: APriori = DEFAULT) -> Layout:
    """``lay`` with each FOV's points of ``grid`` (if any, inside the edge margin of ``prior``) after its own."""
    if grid is None:
        return lay
    extra = layout(nominal, grid, prior=prior)
    return Layout(lay.fovs, lay.stations, [np.vstack([a, b]) for a, b in zip(lay.points, extra.points)])


def evaluate_allocation(problem: Any, bound: Bound, settle_s: float) -> tuple[Any, Layout]:
    """The cheapest rounded allocation (with or without a complement grid) that meets the targets and the effects
    (an :class:`.search.Evaluation`), and its layout."""
    done = [_evaluate(problem, bound, settle_s, grid) for grid in COMPLEMENTS]
    ok = [d for d in done if d[0].feasible]
    return min(ok, key=lambda d: d[0].seconds) if ok else done[0]


def _evaluate(problem: Any, bound: Bound, settle_s: float, grid: Candidate | None) -> tuple[Any, Layout]:
    from .search import Evaluation, predicted_layout, shortfall

    alloc = Allocation(int(math.ceil(bound.frames_design)), CHUNK_FRAMES, settle_s, complement=grid)
    for _ in range(6):
        lay = with_complement(allocated_layout(bound, alloc), problem.nominal, grid, problem.prior)
        pred, sig, n, seconds = predicted_layout(problem, lay, alloc)
        grow = shortfall(problem, pred, sig)
        if grow <= 1.0:
            return Evaluation(alloc, seconds, pred.sigma, sig, True, n), lay
        alloc = Allocation(int(math.ceil(alloc.total_frames * grow * 1.005)), alloc.frames, settle_s, complement=grid)
    return Evaluation(alloc, math.inf, pred.sigma, sig, False, n, "the rounded allocation did not converge"), lay
