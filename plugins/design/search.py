"""The search: the track of least lab time that meets the σ targets and reveals every effect.

Stop and stare: for each candidate geometry (:class:`.tracks.Candidate` without its frame count) the information
of one frame per point fixes the frames per point the σ targets need (σ ∝ 1/√frames); the effects' significance
(∝ √frames, and growing with the run's duration for drifts) may ask for more.

Sweeps: for each raster (:class:`.sweeps.SweepCandidate` without its rate) the rate is the unknown: the frames of
a line are ∝ 1/rate, so σ² ∝ rate but for the smear's growth of σ (:func:`.information.smear_factor`); the rate is
iterated to the fastest one that meets the targets and the effects. The search's information of a line sums
groups of consecutive frames at their mean angles and time (:func:`.sweeps.grouped`, about 40 a line); the
winner's figures are recomputed with every frame its own row (:func:`sweep_exact`).

The lab time of every result is the dry run's (:mod:`.labtime`). Candidates are evaluated in parallel (:func:`metrostand.parallel.map_trials`:
local processes, or a dask.distributed cluster).
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

from metrostand.plugins.multifov.model import Effect, Observations

from . import information as inf
from .labtime import StandTiming
from .margin import DEFAULT, APriori
from . import sweeps as SW
from .tracks import PAPER, Candidate, effect_point, layout, nominal_model, timed_track

MIN_SIGNIFICANCE = 5.0
MAX_FRAMES = 2000  # frames per point beyond which a candidate is not worth a lab's time (a 200 s dwell)
# the grids' half widths follow the usable field too (:func:`grid_half_widths`): 4.0–5.0° at the default margin
GRID = {"side": (5, 7, 9, 11, 13, 17), "inner_stations": (1, 2, 3, 4), "order": ("zigzag", "shuffled")}
SWEEP_GRID = {"axis": ("outer", "middle"), "lines": (3, 4, 5, 7), "inner_stations": (1, 2, 3, 4), "passes": (1, 2)}
# the rasters' half widths follow the usable half field (:func:`.sweeps.field_half_width`: what the a-priori edge margin,
# :mod:`.margin`, leaves of the image): the first multiple of the step at or beyond it, and the next; lines farther out
# are cut to little (measured on the paper's stand at the default margin, field 4.225°, so 4.25° and 4.5°: 4.25° best,
# 4.75° 5 % slower, 4.0° 23 % slower)
SWEEP_WIDTHS = 2
START_RATE_DEG_S = 0.1
MIN_RATE_DEG_S = 0.002  # slower, a line of 9° takes over an hour: not worth a lab's time


@dataclass
class Problem:
    """What the search needs: the nominal block, the stand's timing, the centroid σ per frame (px), the σ targets
    per quantity (model units), the effects to reveal with the scale of their stated size, the settle (s), the a-priori
    uncertainty that sets the points' edge margin."""

    nominal: dict[str, Any]
    timing: StandTiming
    sigma_px: float
    targets: dict[str, float]
    effects: list[Effect]
    effect_scale: dict[str, float] = field(default_factory=dict)  # by effect label, default 1 (the stated size)
    settle_s: float = 0.5
    min_significance: float = MIN_SIGNIFICANCE
    prior: APriori = DEFAULT  # what moves a spot before a calibration: each point's edge margin (:mod:`.margin`)


@dataclass
class Evaluation:
    """A candidate with the frames it needs: its lab time (s), predicted σ, each effect's significance."""

    candidate: Any  # a Candidate, or an allocation.Allocation
    seconds: float
    sigma: dict[str, float]
    significance: dict[str, float]
    feasible: bool
    points: int
    why: str = ""

    def worst_ratio(self, targets: dict[str, float]) -> tuple[str, float]:
        r = {k: self.sigma[k] / t for k, t in targets.items()}
        k = max(r, key=r.get)
        return k, r[k]


def point_obs(track: Any) -> tuple[Observations, np.ndarray]:
    """One row per point at its mid-exposure time (the model is linear in time for the drifts), and its frames."""
    nf = track.frame_t.shape[1]
    return Observations(track.fov, track.angles_deg, track.frame_t.mean(1), t0_fov=track.t0_fov()), np.full(len(track.fov), nf)


def predicted(problem: Problem, cand: Candidate, effects: bool = True) -> tuple[inf.Prediction, dict[str, float], int, float]:
    """σ prediction and effect significances (``effects``; else none) of ``cand`` as given (its frames), the number of
    points, lab time (s)."""
    return predicted_layout(problem, layout(problem.nominal, cand, prior=problem.prior), cand, effects)


def predicted_layout(problem: Problem, lay: Any, cand: Any, effects: bool = True) -> tuple[inf.Prediction, dict[str, float], int, float]:
    """:func:`predicted` of the points of a layout with ``cand``'s frames per point and settle."""
    track, seconds = timed_track(lay, cand, problem.timing)
    obs, frames = point_obs(track)
    return (*_predict(problem, obs, frames, None, effects), len(obs), seconds)


def _predict(problem: Problem, obs: Observations, frames: np.ndarray, smear_px: np.ndarray | None = None,
             effects: bool = True) -> tuple[inf.Prediction, dict[str, float]]:
    """σ prediction and (``effects``) each effect's significance from rows ``obs`` of ``frames`` frames each (smear
    (n, 2) px)."""
    model, p = nominal_model(problem.nominal)
    keys = inf.base_keys(model)
    A = inf.information(inf.unit_jacobian(model, p, obs), frames, problem.sigma_px, [model.layout.index[k] for k in keys], smear_px)
    return inf.predict_sigma(model, p, A, keys), (significances(problem, obs, frames, smear_px) if effects else {})


def significances(problem: Problem, obs: Observations, frames: np.ndarray, smear_px: np.ndarray | None = None) -> dict[str, float]:
    """Each effect's significance at its scaled size on rows ``obs`` (``frames`` each, smear (n, 2) px), at the values
    the effects are tested at (:func:`.tracks.effect_point`: the nominal ones with the lens' distortion)."""
    model, p = effect_point(problem.nominal, problem.prior)
    return {inf.effect_label(e): inf.effect_significance(model, p, obs, frames, problem.sigma_px, e,
                                                         problem.effect_scale.get(inf.effect_label(e), 1.0), smear_px)["significance"]
            for e in problem.effects}


def evaluate(job: tuple[Problem, Candidate]) -> Evaluation:
    """The frames ``cand`` needs for the targets and the effects (a sweep: its rate), and what it then gives."""
    problem, cand = job
    if isinstance(cand, SW.SweepCandidate):
        return evaluate_sweep(job)
    lay = layout(problem.nominal, cand, prior=problem.prior)  # its points do not depend on the frames per point
    try:
        pred, _, _, _ = predicted_layout(problem, lay, cand.with_frames(1), effects=False)
    except np.linalg.LinAlgError:
        return Evaluation(cand, math.inf, {}, {}, False, 0, "the track cannot determine the base parameters")
    need = max((pred.sigma[k] / t) ** 2 for k, t in problem.targets.items())
    frames = max(1, math.ceil(need * (1 - 1e-9)))
    for _ in range(3):  # the effects may ask for more (drift significance also grows with the run's duration)
        if frames > MAX_FRAMES:
            return Evaluation(cand.with_frames(frames), math.inf, {}, {}, False, 0, f"needs {frames} frames per point")
        pred, sig, n, seconds = predicted_layout(problem, lay, cand.with_frames(frames))
        weak = min(sig.values(), default=math.inf)
        if weak >= problem.min_significance:
            return Evaluation(cand.with_frames(frames), seconds, pred.sigma, sig, True, n)
        frames = math.ceil(frames * (problem.min_significance / max(weak, 1e-9)) ** 2 * 1.01)
    return Evaluation(cand.with_frames(frames), math.inf, pred.sigma, sig, False, n,
                      f"{min(sig, key=sig.get)} below {problem.min_significance:g}σ")


def predicted_sweep(problem: Problem, lay: SW.SweepLayout, cand: SW.SweepCandidate, exact: bool = False, effects: bool = True
                    ) -> tuple[inf.Prediction, dict[str, float], int, float]:
    """σ prediction and (``effects``) effect significances of a swept layout at ``cand``'s rate (every frame its own
    row if ``exact``, else :func:`.sweeps.grouped`), its number of frames and lab time (s)."""
    fr = SW.swept_frames(lay, cand, problem.timing)
    obs, frames, lead = SW.grouped(fr, 1 if exact else SW.rows_per_line(len(fr.fov), lay.lines()))
    smear = SW.smear_px(problem.nominal, obs, SW.frame_axes(lay, fr)[lead], cand.rate_deg_s, problem.timing.frame_period_s)
    return (*_predict(problem, obs, frames, smear, effects), len(fr.fov), fr.seconds)


def shortfall(problem: Problem, pred: inf.Prediction, sig: dict[str, float]) -> float:
    """By how much the information must grow (≤ 1: it meets the targets and every effect): σ² ∝ 1/information,
    significance² ∝ information (to first order)."""
    need = max((pred.sigma[k] / t) ** 2 for k, t in problem.targets.items())
    weak = min(sig.values(), default=math.inf)
    return max(need, math.inf if weak <= 0 else (problem.min_significance / weak) ** 2)


def evaluate_sweep(job: tuple[Problem, SW.SweepCandidate], exact: bool = False) -> Evaluation:
    """The fastest rate of a raster that meets the targets and the effects, and what it then gives: the rate is
    iterated on the targets alone, then with the effects (a sweep's information is ∝ 1/rate, to first order)."""
    problem, cand = job
    lay = SW.sweep_layout(problem.nominal, cand, problem.prior)
    if not lay.lines():
        return Evaluation(cand, math.inf, {}, {}, False, 0, "no line of the raster stays inside the image")
    cap = min(problem.timing.limits[cand.axis].max_rate_deg_s, lay.shortest_deg() / problem.timing.frame_period_s)
    rate, best, effects = min(cand.rate_deg_s, cap), None, False
    for _ in range(10):
        c = cand.with_rate(rate)
        if rate < MIN_RATE_DEG_S:
            return Evaluation(c, math.inf, {}, {}, False, 0, f"needs a rate below {MIN_RATE_DEG_S:g} deg/s")
        try:
            pred, sig, n, seconds = predicted_sweep(problem, lay, c, exact, effects)
            f = 1.0 / shortfall(problem, pred, sig)
        except (np.linalg.LinAlgError, ValueError):
            f = math.nan
        if not (math.isfinite(f) and f > 0):
            return Evaluation(c, math.inf, {}, {}, False, 0, "the track cannot determine the base parameters")
        if effects and f >= 1.0 and (best is None or seconds < best.seconds):
            best = Evaluation(c, seconds, pred.sigma, sig, True, n)
        if f >= 1.0 and (f <= 1.01 or rate >= cap):
            if effects:
                break
            effects = True  # the same rate, now with the effects
            continue
        rate = min(cap, rate * f * (0.997 if f < 1 else 0.999))
    return best or Evaluation(c, math.inf, pred.sigma, sig, False, n, "no rate meets the targets and the effects")


def sweep_exact(problem: Problem, ev: Evaluation) -> Evaluation:
    """A sweep's evaluation redone with every frame its own row (its rate lowered further if that needs it)."""
    return evaluate_sweep((problem, ev.candidate), exact=True)


def sweep_half_widths(field_deg: float) -> tuple[float, ...]:
    """The raster half widths (deg) the search tries for a usable half field of ``field_deg``: :data:`SWEEP_WIDTHS`
    multiples of :data:`.sweeps.WIDTH_STEP_DEG`, the first at or beyond the field."""
    first = SW.steps_beyond(field_deg)
    return tuple((first + i) * SW.WIDTH_STEP_DEG for i in range(SWEEP_WIDTHS))


def grid_half_widths(field: dict[str, float]) -> tuple[float, ...]:
    """The grid half widths (deg) the search tries for the usable half field along each axis (:func:`.sweeps.usable_field`):
    the multiples of :data:`.sweeps.WIDTH_STEP_DEG` from the last at or below the narrower axis' to the first at or
    beyond the wider one's. A grid is square and the margin cuts it to the image, so its widths range from the
    image's narrow side (every point inside) to its wide side (the rim points of the narrow one cut)."""
    low = math.floor(min(field.values()) / SW.WIDTH_STEP_DEG + 1e-9)
    return tuple(k * SW.WIDTH_STEP_DEG for k in range(low, SW.steps_beyond(max(field.values())) + 1))


def sweep_candidates(field_deg: float, grid: dict[str, Sequence[Any]] | None = None) -> list[SW.SweepCandidate]:
    """The swept rasters of :data:`SWEEP_GRID` at the half widths of a usable half field of ``field_deg``
    (:func:`sweep_half_widths`), ``grid`` replacing any of them."""
    g = {"half_width_deg": sweep_half_widths(field_deg), **SWEEP_GRID, **(grid or {})}
    return [SW.SweepCandidate(a, h, n, k, r, START_RATE_DEG_S) for a, h, n, k, r in
            itertools.product(g["axis"], g["half_width_deg"], g["lines"], g["inner_stations"], g["passes"])]


def candidates(settle_s: float, field: dict[str, float], grid: dict[str, Sequence[Any]] | None = None) -> list[Candidate]:
    """The grids of :data:`GRID` at the half widths of the usable half field ``field`` (:func:`grid_half_widths`),
    ``grid`` replacing any of them."""
    g = {"half_width_deg": grid_half_widths(field), **GRID, **(grid or {})}
    return [Candidate(h, s, k, o, 1, settle_s) for h, s, k, o in
            itertools.product(g["half_width_deg"], g["side"], g["inner_stations"], g["order"])]


def search(problem: Problem, cands: Sequence[Candidate], workers: int | None = None, scheduler: str | None = None,
           progress: Callable[[int, int], None] | None = None) -> tuple[Evaluation | None, list[Evaluation]]:
    """Every candidate evaluated (``progress(done, total)`` as they come in); the feasible one of least lab time
    (None if none is)."""
    from metrostand.parallel import map_trials

    evals = map_trials(evaluate, [(problem, c) for c in cands], workers, scheduler=scheduler, progress=progress)
    ok = [e for e in evals if e.feasible]
    return (min(ok, key=lambda e: e.seconds) if ok else None), evals


def paper_reference(problem: Problem) -> tuple[inf.Prediction, dict[str, float], int, float]:
    """The paper's protocol on this stand (30 frames, 0.5 s settle): its σ, effect significances, points, lab time."""
    return predicted(problem, PAPER)
