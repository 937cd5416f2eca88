"""The paper's Table 3 in simulation: the turntable method against the conventional two-step method.

One trial, for one simulated sensor (a built-in truth of the multifov plugin):

(a) turntable: the paper's protocol simulated (:func:`simulate_dataset`) and :func:`calibrate`d jointly;
(b) conventional: the same lab frames, but each FOV calibrated on its own (single-FOV :func:`calibrate`,
    its rotation and star direction discarded: only f, x0, y0, q1, q2, p1, p2 are kept), then the
    structure M_{S_k}^{S_1} fitted to simulated sky frames (:mod:`.sky_sim`) with those intrinsics held.

Both are scored by section 6 (:func:`~metrostand.plugins.multifov.metrics.angular_distance_errors`) on the same turntable test points, with
their own parameter vector of the one model: for (b) FOV 1's lab rotation and star direction, every
FOV's lab intrinsics, and M_P^{S_k} = (M_{S_k}^{S_1})ᵀ M_P^{S_1} from the sky for k ≥ 2. "Single FOV" is
the mean of the intra-FOV errors over FOVs, "between FOVs" the mean of the inter-FOV errors over pairs.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from metrostand.parallel import map_trials
from metrostand.plugins.multifov.model import Geometry
from metrostand.plugins.multifov.track import TrackOptions

from .sky_sim import SkyErrors, fit_structure, simulate_sky

FORMAT = "metrostand-compare-methods/1"
PAPER_TABLE3 = {  # rad (docs/conventions.md §9); the reductions are those of the printed table
    "turntable": {"intra": 1.0514e-5, "inter": 2.0094e-5},
    "conventional": {"intra": 1.3712e-5, "inter": 4.9416e-5},
    "reduction_pct": {"intra": 23.32, "inter": 59.34},
    "abstract_reduction_pct": {"intra": 20.32, "inter": 59.34},
}
INTRINSICS = ("f", "x0", "y0", "q1", "q2", "p1", "p2")


@dataclass(frozen=True)
class LabProtocol:
    """The turntable protocol of both methods (the paper's by default: the simulation track's defaults)."""

    frames_per_point: int = TrackOptions.frames_per_point
    half_width_deg: float = TrackOptions.half_width_deg
    step_deg: float = TrackOptions.step_deg
    test_every: int = TrackOptions.test_every


@dataclass(frozen=True)
class CompareConfig:
    geometry: str = "paper3"
    trials: int = 20
    seed: int = 1
    lab: LabProtocol = field(default_factory=LabProtocol)
    sky: SkyErrors = field(default_factory=SkyErrors)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


REFERENCES = ("true_star", "own_star")


def _errors(model: Any, p: np.ndarray, test: Any, reference: Any = None) -> dict[str, Any]:
    """Section-6 errors on the test points, per FOV / pair and their means (rad)."""
    from metrostand.plugins.multifov.metrics import angular_distance_errors

    m = angular_distance_errors(model, p, test, reference)
    return {"intra_fov_rad": m["intra_fov_rad"], "inter_fov_rad": m["inter_fov_rad"],
            "intra_mean_rad": float(np.mean(list(m["intra_fov_rad"].values()))),
            "inter_mean_rad": float(np.mean(list(m["inter_fov_rad"].values())))}


def _scores(model: Any, p: np.ndarray, test: Any, truth: tuple[Any, np.ndarray]) -> dict[str, Any]:
    """Errors with the reference angles from the truth (the true star direction, the same for both methods)
    and from the method's own fitted model (section 6 as written)."""
    return {"true_star": _errors(model, p, test, truth), "own_star": _errors(model, p, test)}


def trial(args: tuple[CompareConfig, int]) -> dict[str, Any]:
    """One trial (index ``t``): both methods on one simulated sensor, lab noise and night."""
    from metrostand.plugins.multifov import protocols
    from metrostand.plugins.multifov.estimator import calibrate
    from metrostand.plugins.multifov.simulate import simulate_dataset, truth_model

    cfg, t = args
    lab = cfg.lab
    nominal, truth = protocols.builtin(cfg.geometry)
    ds = simulate_dataset(nominal, truth, frames_per_point=lab.frames_per_point, seed=cfg.seed * 1_000_003 + t,
                          half_width_deg=lab.half_width_deg, step_deg=lab.step_deg, test_every=lab.test_every)
    obs, geometry, nom = ds.points(), ds.geometry(), ds.nominal_values()
    test = obs.subset(obs.test)
    tt = calibrate(ds)
    true = truth_model(tt.model.geometry, truth)  # (model, p): the sensor the sky sees
    # (b) step 1: one single-FOV lab calibration per FOV
    model, lay = tt.model, tt.model.layout
    p_conv = tt.p.copy()
    for k in geometry.fov_ids:
        g1 = Geometry(geometry.pixel_pitch_mm, geometry.image_size_px, (k,), geometry.axes, geometry.star_ref)
        single = calibrate((obs.subset(obs.fov == k), g1, {k: nom[k]}))
        names = INTRINSICS + (("yaw", "pitch", "roll") if k == geometry.fov_ids[0] else ())
        for nm in names:
            p_conv[lay.index[f"{nm}[{k}]"]] = single.p[single.model.layout.index[f"{nm}[{k}]"]]
        if k == geometry.fov_ids[0]:
            for key in ("star_xi", "star_eta"):
                p_conv[lay.index[key]] = single.p[single.model.layout.index[key]]
    # (b) step 2: structure from the sky, intrinsics held at the lab values
    rng = np.random.default_rng([cfg.seed, t, 0x5C7])
    sky = simulate_sky(*true, cfg.sky, rng)
    start = {k: (nom[k].get("yaw", 0.0), nom[k].get("pitch", 0.0), nom[k].get("roll", 0.0)) for k in geometry.fov_ids[1:]}
    sky_model, sky_fit = fit_structure(model, p_conv, sky, cfg.sky.centroid_sigma_px, start)
    for k in geometry.fov_ids[1:]:
        for nm in ("yaw", "pitch", "roll"):
            p_conv[lay.index[f"{nm}[{k}]"]] = sky_fit.p[sky_model.layout.index[f"{nm}[{k}]"]]
    return {"trial": t, "test_points": int(len(test)), "sky_stars": int(len(sky.frame)), "atmosphere": sky.conditions,
            "sky_fit": {"rms_px": sky_fit.rms_px, "chi2_dof": sky_fit.chi2_dof, "iterations": sky_fit.iterations,
                        "converged": sky_fit.converged},
            "turntable": _scores(model, tt.p, test, true), "conventional": _scores(model, p_conv, test, true)}


def _stats(x: list[float]) -> dict[str, float]:
    a = np.asarray(x, float)
    return {"mean": float(a.mean()), "std": float(a.std(ddof=1)) if len(a) > 1 else 0.0}


def _summary(results: list[dict[str, Any]], ref: str) -> dict[str, Any]:
    """Mean ± spread per method and kind, reductions, and the sky's excess error between FOVs."""
    def mean_of(r: dict[str, Any], method: str, kind: str) -> float:
        return r[method][ref][f"{kind}_mean_rad"]

    out: dict[str, Any] = {m: {f"{kind}_rad": _stats([mean_of(r, m, kind) for r in results]) for kind in ("intra", "inter")}
                           for m in ("turntable", "conventional")}
    out["reduction"] = {}
    for kind in ("intra", "inter"):
        per = [100.0 * (1.0 - mean_of(r, "turntable", kind) / mean_of(r, "conventional", kind)) for r in results]
        of_means = 100.0 * (1.0 - out["turntable"][f"{kind}_rad"]["mean"] / out["conventional"][f"{kind}_rad"]["mean"])
        out["reduction"][kind] = {"of_means_pct": of_means, "per_trial_pct": _stats(per)}
    excess = [float(np.sqrt(max(mean_of(r, "conventional", "inter") ** 2 - mean_of(r, "turntable", "inter") ** 2, 0.0)))
              for r in results]
    out["sky_excess_inter_rad"] = _stats(excess)
    floor = PAPER_TABLE3["turntable"]["inter"]
    out["inter_reduction_at_paper_lab_floor_pct"] = _stats([100.0 * (1.0 - floor / np.hypot(floor, e)) for e in excess])
    return out


def run(cfg: CompareConfig, workers: int | None = None) -> dict[str, Any]:
    """All trials (in parallel unless ``workers`` is 1) and the ``metrostand-compare-methods/1`` document."""
    jobs = [(cfg, t) for t in range(cfg.trials)]
    results = map_trials(trial, jobs, workers)
    summary: dict[str, Any] = {ref: _summary(results, ref) for ref in REFERENCES}
    summary["r0_true_arcsec"] = _stats([r["atmosphere"]["r0_true_arcsec"] for r in results])
    return {"format": FORMAT, "config": cfg.to_dict(), "paper": PAPER_TABLE3, "summary": summary, "trials": results}


REFERENCE_LABELS = {"true_star": "reference angles from the true star direction (the same for both methods)",
                    "own_star": "docs/conventions.md §6 as written: reference angles from each method's own fitted star direction"}


def table_markdown(doc: dict[str, Any]) -> str:
    """Table 3 of this run beside the paper's, for both references."""
    cfg, summ, pp = doc["config"], doc["summary"], doc["paper"]
    sky, lab = cfg["sky"], cfg["lab"]

    def ms(d: dict[str, float]) -> str:
        return f"{d['mean']:.4e} ± {d['std']:.1e}"

    lines = [f"Table 3 in simulation: geometry {cfg['geometry']}, {cfg['trials']} trials (seed {cfg['seed']}); "
             "mean ± spread (1σ over trials)"]
    for ref in REFERENCES:
        s = summ[ref]
        lines += ["", f"{REFERENCE_LABELS[ref]}:", "",
                  "| mean angular-distance error | turntable method (rad) | conventional method (rad) "
                  "| reduction (this run) | reduction (paper) |", "| --- | --- | --- | --- | --- |"]
        for kind, label in (("intra", "single FOV"), ("inter", "between FOVs")):
            r = s["reduction"][kind]
            paper = f"{pp['reduction_pct'][kind]:.2f} %"
            if pp["abstract_reduction_pct"][kind] != pp["reduction_pct"][kind]:
                paper += f" (abstract: {pp['abstract_reduction_pct'][kind]:.2f} %)"
            lines.append(f"| {label} | {ms(s['turntable'][f'{kind}_rad'])} | {ms(s['conventional'][f'{kind}_rad'])} | "
                         f"{r['of_means_pct']:.2f} % (per trial {r['per_trial_pct']['mean']:.2f} ± {r['per_trial_pct']['std']:.2f} %) "
                         f"| {paper} |")
        lines += ["", f"Sky's excess between FOVs √(conv² − turntable²): {ms(s['sky_excess_inter_rad'])} rad; in quadrature "
                  f"with the paper's lab floor ({pp['turntable']['inter']:.4e} rad) the inter-FOV reduction would be "
                  f"{s['inter_reduction_at_paper_lab_floor_pct']['mean']:.1f} ± {s['inter_reduction_at_paper_lab_floor_pct']['std']:.1f} %."]
    lines += ["", f"Paper (real dual-FOV prototype): single FOV {pp['turntable']['intra']:.4e} vs {pp['conventional']['intra']:.4e} rad, "
              f"between FOVs {pp['turntable']['inter']:.4e} vs {pp['conventional']['inter']:.4e} rad."]
    r0 = summ["r0_true_arcsec"]
    atm = "vacuum (atmosphere off)" if not sky["atmosphere"] else (
        f"R0 true {r0['mean']:.2f} ± {r0['std']:.2f}″ (P {sky['pressure_hpa'][0]:g} ± {sky['pressure_hpa'][1]:g} hPa, "
        f"T {sky['temperature_c'][0]:g}…{sky['temperature_c'][1]:g} °C), assumed {sky['r0_assumed_arcsec']:.1f}″; colour scatter "
        f"{100 * sky['colour_sigma']:.2g} %; turbulence {sky['jitter_common_arcsec']:g}″ common + {sky['jitter_star_arcsec']:g}″ "
        "per star (1σ per axis at the zenith)")
    lines += ["", f"Sky: {sky['frames']} frames × {sky['stars_per_fov']} stars per FOV, centroid σ {sky['centroid_sigma_px']:g} px, "
              f"catalogue {sky['catalogue_mas']:g} mas; {atm}.",
              f"Lab: ±{lab['half_width_deg']:g}° grid, step {lab['step_deg']:g}°, {lab['frames_per_point']} frames per point, "
              f"test points: every {lab['test_every']}-th point."]
    return "\n".join(lines) + "\n"
