"""The information bound: the fewest frames (hence the least exposure time) any track on the stand could need
for the σ targets, from the continuous relaxation of the frame allocation.

Candidate points: a fine grid over the whole reachable image (every inner-axis station of a fine set) of
every FOV. A design is a share ξ_j ≥ 0 (Σ ξ = 1) of N frames per point; with M(ξ) = Σ ξ_j I_j (I_j the
information of one frame at point j) the σ² of quantity i is c_i(ξ)/N, c_i = g_iᵀ M⁻¹ g_i (g_i its gradient
in the base parameters). The least N is N* = min_ξ max_i c_i(ξ)/t_i² = max_λ min_ξ tr(L_λ M(ξ)⁻¹) with
L_λ = Σ λ_i g_i g_iᵀ / t_i², λ in the simplex (minimax: convex in ξ, linear in λ). For each λ the
multiplicative algorithm (ξ_j ← ξ_j (d_j/φ)^½, d_j = tr(L M⁻¹ I_j M⁻¹), φ = tr(L M⁻¹) = Σ ξ_j d_j) moves ξ
to the L-optimal design, and convexity certifies min_ξ φ ≥ 2φ(ξ) − max_j d_j: a lower bound on N*
whatever the iteration count. λ is moved towards the binding quantities between rounds. The upper value
max_i c_i(ξ)/t_i² is what the continuous design reaches.

Exposures only: moves and settles take time on top, so no track of those points can take less than
N*·frame period; the bound holds for stop-and-stare and sweeps alike (:mod:`.sweep_bound` solves the same
problem over swept lines, with :func:`bound_on`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from metrostand.plugins.multifov.calibration import structure_angles
from metrostand.plugins.multifov.model import MultiFovModel, Observations

from . import information as inf
from .margin import DEFAULT, APriori
from .tracks import Candidate, layout, nominal_model

# the pool's point spacing (deg) and inner-axis stations: 17 × 17 points of ±5° at the default margin. A pool that
# follows a wider usable field keeps the spacing and grows (its points a superset: its bound can only be lower); at
# the same 17 a side it would be coarser (measured with --a-priori star_deg=0.05 principal_point_px=5: ±5.5°, bound
# 0.388 of the paper's time against 0.378 with the ±5° pool that cut the image there)
POOL_SPACING_DEG, POOL_STATIONS = 0.625, 6


def pool_of(nominal: dict[str, Any], prior: APriori = DEFAULT) -> Candidate:
    """The bound's pool of points: the grid of :data:`POOL_SPACING_DEG` over the whole usable image, out to the first
    of its points at or beyond the wider axis' usable half field (:func:`.sweeps.usable_field`), so that it reaches
    every point a candidate grid can (17 × 17 points of ±5.0° at the default margin)."""
    from .sweeps import usable_field

    n = math.ceil(max(usable_field(nominal, prior).values()) / POOL_SPACING_DEG - 1e-9)
    return Candidate(half_width_deg=n * POOL_SPACING_DEG, side=2 * n + 1, inner_stations=POOL_STATIONS)


@dataclass
class Bound:
    """``frames_lower``: certified least total frames N*; ``frames_design``: frames of the best continuous design
    found (≥ N*); ``seconds_lower``: N*·frame period (s); ``points``: candidate points; ``support``: points
    holding 99 % of the best design's frames; ``shares`` that design's share of the frames per pool point
    (in the order of ``pool``, a :class:`.tracks.Layout`)."""

    frames_lower: float
    frames_design: float
    seconds_lower: float
    points: int
    support: int
    rounds: int
    shares: np.ndarray = field(repr=False, default=None)
    pool: Any = field(repr=False, default=None)

    def to_json(self) -> dict[str, Any]:
        return {k: v for k, v in self.__dict__.items() if k not in ("shares", "pool")}


def gradients(model: MultiFovModel, p: np.ndarray, keys: Sequence[str], quantities: Sequence[str], h: float = 1e-7) -> np.ndarray:
    """(m, k) gradient of each quantity (a base key, or ``k->1.yaw`` ...) in the base parameters ``keys``."""
    pos = {k: i for i, k in enumerate(keys)}
    li = model.layout.index
    first = model.geometry.fov_ids[0]
    G = np.zeros((len(quantities), len(keys)))
    for r, q in enumerate(quantities):
        if q in pos:
            G[r, pos[q]] = 1.0
            continue
        pair, angle = q.split(".")
        k = int(pair.split("->")[0])
        a = ("yaw", "pitch", "roll").index(angle)
        nom = tuple(structure_angles(model, p, k, (0.0, 0.0, 0.0)))
        for name in (f"{nm}[{f}]" for f in (first, k) for nm in ("yaw", "pitch", "roll")):
            hi, lo = p.copy(), p.copy()
            hi[li[name]] += h
            lo[li[name]] -= h
            G[r, pos[name]] = (structure_angles(model, hi, k, nom)[a] - structure_angles(model, lo, k, nom)[a]) / (2 * h)
    return G


def minimax_shares(J: np.ndarray, G: np.ndarray, group: np.ndarray, rounds: int, inner: int) -> tuple[float, float, np.ndarray]:
    """The minimax design over groups of points: ``J`` (2n, k) whitened rows u, v of each point, ``G`` (m, k) rows
    g_i / t_i, ``group`` (n,) the group of each point (a point alone, or the samples of a swept line: a frame of a
    group is taken at one of its points, evenly). Returns the certified lower N*, the best design's max_i c_i and its
    shares per group."""
    count = np.bincount(group).astype(float)
    g = len(count)

    def info(xi: np.ndarray) -> np.ndarray:
        return J.T @ (np.repeat(xi[group] / count[group], 2)[:, None] * J)
    xi = np.full(g, 1.0 / g)
    lam = np.full(len(G), 1.0 / len(G))
    best_lower, best_upper, best_xi = 0.0, np.inf, xi
    for _ in range(rounds):
        L = G.T @ (lam[:, None] * G)
        for _ in range(inner):
            Minv = np.linalg.inv(info(xi))
            d = np.bincount(group, np.sum((J @ (Minv @ L @ Minv)) * J, axis=1).reshape(-1, 2).sum(1)) / count
            phi = float(np.sum(xi * d))
            best_lower = max(best_lower, 2 * phi - float(d.max()))
            xi = xi * np.sqrt(np.clip(d, 0.0, None) / phi)
            xi /= xi.sum()
        c = np.einsum("ik,kl,il->i", G, np.linalg.inv(info(xi)), G)
        if c.max() < best_upper:
            best_upper, best_xi = float(c.max()), xi.copy()
        lam = lam * (c / c.max()) ** 4
        lam /= lam.sum()
    return best_lower, best_upper, best_xi


def bound_on(model: MultiFovModel, p: np.ndarray, obs: Observations, group: np.ndarray, sigma_px: float,
             targets: dict[str, float], rounds: int, inner: int) -> tuple[float, float, np.ndarray, int]:
    """:func:`minimax_shares` for ``targets`` (σ per quantity, model units) over the rows ``obs`` in groups ``group``
    with ``sigma_px`` per frame: the certified lower N*, the best design's frames, its shares per group and the
    groups holding 99 % of its frames."""
    keys = inf.base_keys(model)
    J = inf.unit_jacobian(model, p, obs)[:, :, [model.layout.index[k] for k in keys]] / sigma_px
    J = J.reshape(-1, len(keys))  # rows u, v of each row of obs
    names = list(targets)
    G = gradients(model, p, keys, names) / np.array([targets[q] for q in names])[:, None]  # rows g_i / t_i
    lower, upper, xi = minimax_shares(J, G, group, rounds, inner)
    support = int(np.searchsorted(np.cumsum(np.sort(xi)[::-1]), 0.99) + 1)
    return lower, upper, xi, support


def information_bound(nominal: dict[str, Any], sigma_px: float, targets: dict[str, float], frame_period_s: float,
                      pool: Candidate | None = None, rounds: int = 25, inner: int = 60, prior: APriori = DEFAULT) -> Bound:
    """The bound for ``targets`` (σ per quantity, model units) with ``sigma_px`` per frame over ``pool``'s points (those
    inside the edge margin of ``prior``; default :func:`pool_of`)."""
    model, p = nominal_model(nominal)
    lay = layout(nominal, pool or pool_of(nominal, prior), prior=prior)
    n = len(lay.fov())
    obs = Observations(lay.fov(), lay.angles(), np.zeros(n))
    best_lower, best_upper, best_xi, support = bound_on(model, p, obs, np.arange(n), sigma_px, targets, rounds, inner)
    return Bound(best_lower, best_upper, best_lower * frame_period_s, n, support, rounds, best_xi, lay)
