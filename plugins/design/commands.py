"""``metrostand design --stand STAND [--targets Q=SIGMA ...] [--scheduler tcp://HOST:PORT] --out DIR``.

Writes into DIR: ``track.yaml`` (the designed procedure), ``design.json`` (``metrostand-design/1``) and
``report.md``. Targets default to ``--margin`` (0.8) times the σ of the paper's protocol (30 frames a
point) on the same stand, for f, x0, y0, q1, q2, p1, p2 of every FOV and every structure angle: the
margin leaves room for the Monte Carlo's own scatter when it confirms the design (``--trials``).
"""
from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from metrostand.errors import UserError
from metrostand.options import integer, number, output_folder
from metrostand.parallel import check_scheduler, scheduler_address

FORMAT = "metrostand-design/1"
DEFAULT_MARGIN = 0.8
SWEEP_BOUND_ROUNDS = 10  # its certified lower value moves by < 0.1 % from 10 to 25 rounds on the paper's stand


def _positive(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"expected a finite number > 0, got {text!r}")
    return v


def _pair(text: str, value: Callable[[str], float] = _positive) -> tuple[str, float]:
    name, sep, number_ = text.partition("=")
    if not sep or not name:
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {text!r}")
    return name.strip(), value(number_)


def _signed_pair(text: str) -> tuple[str, float]:
    """NAME=VALUE with any finite VALUE (``--a-priori``: the distortion may be ≤ 0; :func:`.margin.given` checks the
    half-widths)."""
    return _pair(text, number())


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("--stand", required=True, help="stand file (its stage limits, sensor frame period, nominal.multifov)")
    p.add_argument("--out", type=output_folder, required=True, help="folder for track.yaml, design.json and report.md (created)")
    p.add_argument("--targets", nargs="*", type=_pair, default=[], metavar="Q=SIGMA",
                   help="σ targets in model units (rad, mm, px) by quantity: f[1]=1e-4, f=1e-4 (every FOV), "
                        "2->1.yaw=4e-5, structure=4e-5 (every structure angle); others: --margin × the paper's σ")
    p.add_argument("--margin", type=_positive, default=DEFAULT_MARGIN,
                   help=f"default targets as a fraction of the paper protocol's σ (default {DEFAULT_MARGIN})")
    p.add_argument("--effect-scale", nargs="*", type=_pair, default=[], metavar="EFFECT=SCALE",
                   help="size each effect must be detected at (≥ 5σ), as a multiple of its stated size (default 1)")
    p.add_argument("--a-priori", nargs="*", type=_signed_pair, default=[], metavar="INPUT=VALUE",
                   help="a-priori half-widths of what moves a spot, setting each point's edge margin: star_deg, install_deg, "
                        "mount_deg, principal_point_px, focal_mm, and k (σ of the margin); default: the paper's sensors' largest "
                        "deviations (docs/design.md, Edge margin); and the lens' distortion q1, q2, p1, p2 the effects are "
                        "tested at where the nominal block states none (default: the paper's prototype, docs/design.md, Effects)")
    p.add_argument("--settle", type=number(0), default=0.5, help="settle after each move before capturing, s (default 0.5, the paper's)")
    p.add_argument("--trials", type=int, default=0, help="Monte Carlo trials of the designed track and the paper's (default 0: none)")
    p.add_argument("--seed", type=integer(0), default=1, help="Monte Carlo seed (default 1)")
    p.add_argument("--workers", type=integer(1), default=None, help="local processes (default: all cores)")
    p.add_argument("--scheduler", default=None, type=scheduler_address, help="run candidates and trials on this dask.distributed scheduler (tcp://HOST:PORT)")


@dataclass
class Setup:
    """A stand's design inputs: nominal block, timing, centroid σ, the truth the Monte Carlo simulates."""

    nominal: dict[str, Any]
    timing: Any
    sigma_px: float
    truth: dict[str, Any]


def stand_setup(stand: str | Path) -> Setup:
    """Nominal block, timing and σ of a stand file; the truth of its simulated sensor (else the nominal values)."""
    import copy

    from metrostand.plugins.multifov import nominal as nominal_section
    from metrostand.plugins.multifov import protocols
    from metrostand.registry import default_registry
    from metrostand.stand import load_stand

    from .labtime import stand_timing

    registry = default_registry()
    spec = load_stand(stand, registry)
    nom = nominal_section.of_stand(spec.data)
    if not nom or not nom.get("sensor", {}).get("fovs"):
        raise UserError("the stand has no nominal.multifov block with sensor FOVs: nothing to design for", file=stand,
                        hint="add nominal: {multifov: ...} (docs/calibration.md)")
    sigma = nom.get("centroid_sigma_px")
    if not sigma:
        raise UserError("nominal.multifov has no centroid_sigma_px: the information of a frame is unknown", file=stand,
                        hint="give the centroid noise per frame (px)")
    timing = stand_timing(stand, registry)
    truth = _nominal_truth(nom)
    sensor = spec.devices[timing.sensor]
    if sensor.get("plugin") == "sim_multifov":
        settings = sensor.get("settings", {})
        _, truth = protocols.builtin(settings.get("builtin", "paper3"))
        truth.update(copy.deepcopy(settings.get("truth", {})))
    return Setup(nom, timing, float(sigma), truth)


def _nominal_truth(nom: dict[str, Any]) -> dict[str, Any]:
    star = nom.get("star_simulator", {"alpha_deg": 0.0, "beta_deg": 90.0})
    return {"alpha_deg": star["alpha_deg"], "beta_deg": star["beta_deg"], "fovs": [dict(f) for f in nom["sensor"]["fovs"]]}


def resolve_targets(paper: dict[str, float], given: list[tuple[str, float]], margin: float) -> dict[str, float]:
    """Targets per quantity: ``margin`` × the paper's σ, replaced by the given ones (exact keys, a name for every
    FOV, ``structure`` for every structure angle)."""
    out = {k: margin * v for k, v in paper.items()}
    for name, value in given:
        hit = [k for k in out if k == name or k.split("[")[0] == name or (name == "structure" and "->" in k)]
        if not hit:
            raise UserError(f"--targets {name}: no such quantity", hint=f"quantities: {', '.join(out)}")
        out.update({k: value for k in hit})
    return out


def design(stand: str | Path, *, targets: list[tuple[str, float]] = (), margin: float = DEFAULT_MARGIN,
           effect_scale: list[tuple[str, float]] = (), settle_s: float = 0.5, workers: int | None = None,
           scheduler: str | None = None, grid: dict[str, Any] | None = None, sweep_grid: dict[str, Any] | None = None,
           pool: Any = None, rounds: int = 25, a_priori: list[tuple[str, float]] = (), progress: Any = None) -> dict[str, Any]:
    """The design document (``metrostand-design/1``) of a stand; ``grid`` and ``sweep_grid`` narrow the candidate
    families (stop-and-stare grids, swept rasters), ``pool`` (the bound's candidate points, default
    :func:`.bound.pool_of`) and ``rounds`` (of the bound's λ) make the bound coarser; ``a_priori`` replaces half-widths
    of :class:`.margin.APriori` (the points' edge margin). Beside the JSON, ``layout``, ``track`` and ``prior`` hold the
    designed layout, its candidate and the :class:`.margin.APriori` the search used (objects, for the Monte Carlo).
    ``progress`` (a :class:`metrostand.progress.Progress`) is told each stage once the inputs are checked, and the
    search's candidates as they come in; the document does not depend on it."""
    from metrostand.plugins.diagnosis.diagnose import registry_effects

    from . import information as inf
    from . import search as S
    from .allocation import evaluate_allocation
    from .bound import information_bound, pool_of
    from .margin import given
    from .sweep_bound import sweep_bound
    from .sweeps import SweepCandidate, sweep_layout, usable_field
    from .tracks import PAPER, layout

    t0 = time.perf_counter()
    setup = stand_setup(stand)
    effects = inf.catalogue_effects(registry_effects())
    labels = {inf.effect_label(e) for e in effects} | {e.id for e in effects}
    for name, _ in effect_scale:
        if name not in labels:
            raise UserError(f"--effect-scale {name}: no such effect", hint=f"effects: {', '.join(sorted(labels))}")
    scale = {inf.effect_label(e): dict(effect_scale).get(inf.effect_label(e), dict(effect_scale).get(e.id, 1.0)) for e in effects}
    prior = given(list(a_priori))
    problem = S.Problem(setup.nominal, setup.timing, setup.sigma_px, {}, effects, scale, settle_s, prior=prior)
    paper_pred, paper_sig, paper_points, paper_s = S.paper_reference(problem)
    problem.targets = resolve_targets(paper_pred.targeted(), list(targets), margin)
    stage = progress.stage if progress is not None else (lambda label, total=None: None)
    stage("effects on the pool")
    # effects whose signature the base parameters absorb on every candidate track (at the nominal values with the lens'
    # distortion, :func:`.tracks.effect_point`): no track reveals them
    pool = pool or pool_of(setup.nominal, prior)
    on_pool = pool_significance(problem, pool)
    blind = sorted(k for k, v in on_pool.items() if v < problem.min_significance)
    problem.effects = [e for e in effects if inf.effect_label(e) not in blind]
    field = usable_field(setup.nominal, prior)  # the grids' and rasters' half widths follow what the edge margin leaves
    cands = S.candidates(settle_s, field, grid) + S.sweep_candidates(min(field.values()), sweep_grid)
    stage("search: grids, sweeps", len(cands))
    _, evals = S.search(problem, cands, workers, scheduler, progress)
    swept = [isinstance(e.candidate, SweepCandidate) for e in evals]
    grid_best = _least([e for e, s in zip(evals, swept) if not s])
    sweep_best = _least([e for e, s in zip(evals, swept) if s])
    if sweep_best is not None:  # its figures with every frame its own row, not the search's grouped frames
        stage("best sweep, every frame")
        sweep_best = S.sweep_exact(problem, sweep_best)
    stage("information bound")
    bound = information_bound(setup.nominal, setup.sigma_px, problem.targets, setup.timing.frame_period_s, pool, rounds, prior=prior)
    stage("swept tracks' bound")
    lines = sweep_bound(setup.nominal, setup.sigma_px, problem.targets, setup.timing.frame_period_s, min(rounds, SWEEP_BOUND_ROUNDS),
                        prior=prior)
    stage("allocation")
    allocated, alloc_layout = evaluate_allocation(problem, bound, settle_s)
    ranked = sorted((e for e in (grid_best, allocated, sweep_best) if e is not None and e.feasible), key=lambda e: e.seconds)
    if not ranked:
        raise UserError("no candidate track meets the targets with every effect detectable",
                        hint="relax --targets or --margin, or lower --effect-scale")
    best = ranked[0]
    if best is allocated:
        lay = alloc_layout
    elif best is sweep_best:
        lay = sweep_layout(setup.nominal, best.candidate, prior)
    else:
        lay = layout(setup.nominal, best.candidate, prior=prior)
    ratio = {k: best.sigma[k] / paper_pred.sigma[k] for k in problem.targets}
    stop = _least([e for e in (grid_best, allocated) if e is not None])
    other = sweep_best if _family(best) == "stop_and_stare" else stop
    other = other if other is not None and other.feasible else None
    doc = {
        "format": FORMAT, "stand": str(stand), "sigma_px": setup.sigma_px, "frame_period_s": setup.timing.frame_period_s,
        "targets": problem.targets, "margin": margin, "effect_scale": scale,
        "paper": {"candidate": PAPER.to_json(), "points": paper_points, "lab_time_s": paper_s,
                  "sigma": paper_pred.targeted(), "significance": paper_sig},
        "design": {"family": _family(best), "candidate": best.candidate.to_json(), "points": best.points, "lab_time_s": best.seconds,
                   "frames": _frames(best),
                   "lab_time_over_paper": best.seconds / paper_s, "sigma": {k: best.sigma[k] for k in problem.targets},
                   "sigma_over_paper": ratio, "significance": best.significance},
        "bound": {**bound.to_json(), "over_paper": bound.seconds_lower / paper_s},
        "edge_margin": edge_margin(setup.nominal, bound.pool, prior),
        "usable_field": usable_field_json(field, pool),
        "sweep_bound": {**lines, "over_paper": lines["seconds_lower"] / paper_s,
                        "over_stop_and_stare": None if stop is None else lines["seconds_lower"] / stop.seconds},
        "not_revealable": {k: {"significance_on_pool": on_pool[k], "why": "its signature lies in the span of the base parameters at "
                                                                        "the nominal values with the lens' distortion on every candidate point"}
                           for k in blind},
        "families": {"stop_and_stare": _summary(stop, paper_s, bound, setup.timing.frame_period_s),
                     "sweep": _summary(sweep_best, paper_s, bound, setup.timing.frame_period_s),
                     "winner": _family(best), "other_over_winner": None if other is None else other.seconds / best.seconds},
        "search": {"candidates": len(evals), "sweep_candidates": sum(swept), "feasible": sum(e.feasible for e in evals),
                   "seconds": time.perf_counter() - t0,
                   "ranking": [{"candidate": e.candidate.to_json(), "lab_time_s": e.seconds, "points": e.points}
                               for e in sorted((e for e in evals if e.feasible), key=lambda e: e.seconds)[:10]],
                   "best_grid": None if grid_best is None else {"candidate": grid_best.candidate.to_json(),
                                                                "lab_time_s": grid_best.seconds, "points": grid_best.points},
                   "best_sweep": None if sweep_best is None else {"candidate": sweep_best.candidate.to_json(),
                                                                  "lab_time_s": sweep_best.seconds, "points": sweep_best.points},
                   "allocated": {"candidate": allocated.candidate.to_json(), "lab_time_s": allocated.seconds,
                                 "points": allocated.points, "feasible": allocated.feasible}},
        "layout": lay,
        "track": best.candidate,
        "prior": prior,
    }
    return doc


def usable_field_json(field: dict[str, float], pool: Any) -> dict[str, Any]:
    """The usable half field (deg) along each axis (:func:`.sweeps.usable_field`) and the half widths that follow it."""
    from .search import grid_half_widths, sweep_half_widths

    return {"half_width_deg": field, "grid_half_widths_deg": list(grid_half_widths(field)),
            "sweep_half_widths_deg": list(sweep_half_widths(min(field.values()))), "pool_half_width_deg": pool.half_width_deg}


def edge_margin(nominal: dict[str, Any], pool: Any, prior: Any) -> dict[str, Any]:
    """The a-priori edge margin (:mod:`.margin`) over the bound's pool of points (the whole reachable image)."""
    from .margin import summary
    from .tracks import nominal_model

    return summary(*nominal_model(nominal), pool.fovs, pool.points, prior)


def _least(evals: list[Any]) -> Any:
    """The feasible evaluation of least lab time (None if none is)."""
    return min((e for e in evals if e.feasible), key=lambda e: e.seconds, default=None)


def _family(ev: Any) -> str:
    from .sweeps import SweepCandidate

    return "sweep" if isinstance(ev.candidate, SweepCandidate) else "stop_and_stare"


def _frames(ev: Any) -> int:
    """Frames of an evaluated track: one a point for sweeps, ``frames`` a point (visit) otherwise."""
    return ev.points if _family(ev) == "sweep" else ev.points * ev.candidate.frames


def _summary(ev: Any, paper_s: float, bound: Any, frame_period_s: float) -> dict[str, Any] | None:
    """A family's best track: lab time (s, and over the paper's), its frames and their number over the bound's N*, and
    the share of its lab time spent exposing (frames × the frame period, s)."""
    if ev is None or not ev.feasible:
        return None
    return {"candidate": ev.candidate.to_json(), "lab_time_s": ev.seconds, "over_paper": ev.seconds / paper_s,
            "frames": _frames(ev), "frames_over_bound": _frames(ev) / bound.frames_lower,
            "exposure_share": _frames(ev) * frame_period_s / ev.seconds}


def pool_significance(problem: Any, pool: Any) -> dict[str, float]:
    """Each effect's significance on the bound's pool of points (every station, the whole image) at 30 frames a point."""
    from .search import point_obs, significances
    from .tracks import layout, timed_track

    pool = pool.with_frames(30)
    track, _ = timed_track(layout(problem.nominal, pool, prior=problem.prior), pool, problem.timing)
    return significances(problem, *point_obs(track))


def run(args: argparse.Namespace) -> int:
    from . import verify
    from .procedure import procedure_yaml
    from .report import describe, families_line, report_markdown
    from .sweeps import track_of
    from .tracks import PAPER, layout

    if args.trials < 0:
        raise UserError(f"--trials {args.trials}: must be >= 0")
    if args.scheduler is not None:
        check_scheduler(args.scheduler)  # before any work: the search would meet it after the pool's effects
    from metrostand.progress import Progress

    out = Path(args.out)
    progress = Progress("design", "design")
    try:
        doc = design(args.stand, targets=args.targets, margin=args.margin, effect_scale=args.effect_scale, settle_s=args.settle,
                     workers=args.workers, scheduler=args.scheduler, a_priori=args.a_priori, progress=progress)
        lay, cand, prior = doc.pop("layout"), doc.pop("track"), doc.pop("prior")
        d = doc["design"]
        out.mkdir(parents=True, exist_ok=True)
        text = procedure_yaml(lay, cand, "designed_track",
                              f"Designed by metrostand design for {args.stand}: {describe(d['candidate'], d['points'])} "
                              f"{d['lab_time_s'] / 3600:.2f} h on the stand ({d['lab_time_over_paper']:.3f} of the paper's protocol).")
        (out / "track.yaml").write_text(text, encoding="utf-8")
        if args.trials:
            setup = stand_setup(args.stand)
            mc = {}
            paper = layout(setup.nominal, PAPER, prior=prior)  # inside the margin the search kept
            for name, c, lay_ in (("design", cand, lay), ("paper", PAPER, paper)):
                track, _ = track_of(lay_, c, setup.timing)
                progress.stage(f"Monte Carlo, {name} track", args.trials)
                mc[name] = verify.summarise(verify.run(setup.nominal, setup.truth, track, setup.sigma_px, args.trials, args.seed,
                                                       args.workers, args.scheduler, progress))
            doc["monte_carlo"] = {"trials": args.trials, "seed": args.seed, **mc}
    finally:
        progress.close()
    (out / "design.json").write_text(json.dumps(doc, indent=1, default=float), encoding="utf-8")
    (out / "report.md").write_text(report_markdown(doc), encoding="utf-8")
    print(f"designed track ({d['family'].replace('_', '-')}): {describe(d['candidate'], d['points'])} "
          f"{d['lab_time_s'] / 3600:.2f} h on the stand = {d['lab_time_over_paper']:.3f} of the paper's protocol "
          f"({doc['paper']['lab_time_s'] / 3600:.2f} h); information bound {doc['bound']['seconds_lower'] / 3600:.2f} h "
          f"({doc['bound']['over_paper']:.3f})")
    print(families_line(doc["families"]))
    weakest = min(d["significance"], key=d["significance"].get)
    print(f"worst σ / paper's σ: {max(d['sigma_over_paper'].values()):.3f}; weakest effect {weakest} at "
          f"{d['significance'][weakest]:.1f}σ" + (f"; not revealable by any track: {', '.join(doc['not_revealable'])}"
                                                  if doc["not_revealable"] else ""))
    print(f"-> {out / 'track.yaml'}, {out / 'design.json'}, {out / 'report.md'}")
    return 0
