"""The diagnosis of issue 5: does the base model explain the data, which catalogue effects does it miss,
what does including them gain, and which effects can this track not see?

Statistics (all on the calibration points; test points only score the result):

- χ² of the base fit against the known centroid noise (descriptor, or frame scatter);
- candidates: every catalogue effect not yet in the model is fitted on top of the current model;
  its evidence is the likelihood ratio Δχ² on k = its number of free parameters, divided by the
  candidate's χ²/dof when that exceeds 1 (quasi-likelihood: unexplained structure does not make
  every candidate look significant). An encoder error is first located by a periodogram per axis;
  its p-value is that of the maximum of the scan over M independent periods. Outliers are tested by
  the largest per-point χ² against the Bonferroni bound over the points.
- multiple testing: at each forward step the p-values are Bonferroni-adjusted over the candidates
  tried (family size K, an encoder axis counting once: its scan is already corrected), and the best
  candidate is added while its adjusted p < α (default 0.01; :func:`.selection.forward_select`). Under the
  base model the first step controls the family-wise false-alarm rate at α.
- observability: for every effect not named, the part of its signature at a stated magnitude (its
  ``stated()``) that the current model's parameters cannot absorb gives the noncentrality λ of the
  selection test, hence the power to detect it; below 50 % power it is listed as unobservable, with
  the calibration bias it hides (section-6 errors of the absorbed fit against the truth) and the
  detection power under alternative tracks (more inner-axis stations, shuffled order, revisits).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from metrostand.plugins.multifov.model import BASE_FOV_NAMES, Effect, Geometry, MultiFovModel, Observations

from . import structure
from .selection import Scored, forward_select
from metrostand.plugins.multifov.estimator import FitResult, UndeterminedParametersError, calibrate, fit
from metrostand.plugins.multifov.metrics import angular_distance_errors

STATED_PERIOD_DEG = {"outer": 2.0, "middle": 2.0, "inner": 360.0 / 7}  # inner: not commensurate with stations


@dataclass
class Problem:
    """What the diagnosis works on: geometry, points (averaged, ``sigma_px`` of the mean, test flags), and the
    nominal per-FOV values (model units) the paper's two stages start from."""

    geometry: Geometry
    obs: Observations
    nominal: dict[int, dict[str, float]]
    sigma_source: str = "descriptor"  # or "frame_scatter"
    centroid_sigma_px: float | None = None
    name: str = ""


@dataclass
class Stage:
    """A fitted model: its effects, the fit, and the free keys."""

    effects: list[Effect]
    model: MultiFovModel
    fit: FitResult
    obs: Observations  # the calibration points it was fitted on
    screens_outliers: bool = False  # test points are screened with the same rule before scoring

    @property
    def free(self) -> list[str]:
        return self.fit.free_keys


@dataclass
class Candidate:
    effect: Effect
    trials: float = 1.0  # scan multiplicity (encoder period search)
    init: dict[str, float] = field(default_factory=dict)
    stage: Stage | None = None
    delta_chi2: float = 0.0
    dof: int = 0
    log_p: float = 0.0
    status: str = "fitted"
    test: tuple[dict, dict] | None = None
    rejected: np.ndarray | None = None


def registry_effects() -> dict[str, Any]:
    from metrostand.registry import default_registry

    return {k: v.factory for k, v in default_registry().all("model_extensions").items()}


def base_free(layout, names: Sequence[str] = BASE_FOV_NAMES) -> list[str]:
    return ["star_xi", "star_eta"] + [f"{k}[{f}]" for f in layout.fov_ids for k in names]


def transfer(src: MultiFovModel, p: np.ndarray, dst: MultiFovModel, init: dict[str, float] | None = None) -> np.ndarray:
    """A vector of ``dst`` with the values of ``src``'s keys (others at their defaults, then ``init``)."""
    q = dst.vector()
    for k, i in dst.layout.index.items():
        if k in src.layout.index:
            q[i] = p[src.layout.index[k]]
    for k, v in (init or {}).items():
        q[dst.layout.index[k]] = v
    return q


def effect_keys(effects: Sequence[Effect], layout, geometry) -> list[str]:
    return [k for e in effects for k in (e.fit_keys(layout, geometry) if hasattr(e, "fit_keys") else [])]


def fit_stage(problem: Problem, effects: list[Effect], obs: Observations, p_from: tuple[MultiFovModel, np.ndarray],
              init: dict[str, float] | None = None, loss: str = "linear", screens_outliers: bool = False) -> Stage:
    model = MultiFovModel(problem.geometry, effects)
    p0 = transfer(*p_from, model, init)
    free = base_free(model.layout) + effect_keys(effects, model.layout, problem.geometry)
    return Stage(effects, model, fit(model, obs, p0, free, loss=loss), obs, screens_outliers)


def fit_base(problem: Problem, obs: Observations) -> Stage:
    """The paper's two stages from the nominal values: pinhole, then the full base model."""
    res = calibrate((obs, problem.geometry, problem.nominal))
    return Stage([], res.model, res.stage2, obs)


def weights(obs: Observations) -> np.ndarray:
    return 1.0 / np.repeat(obs.sigma_px, 2)


def normalised_residuals(stage: Stage) -> np.ndarray:
    return stage.fit.residuals_px.ravel() * weights(stage.obs)


def screened(stage: Stage, test: Observations, alpha: float = 0.01) -> Observations:
    """Test points without those the outlier rule rejects (when the stage rejects outliers)."""
    if not stage.screens_outliers or not len(test):
        return test
    r = (test.uv_px - stage.model.predict(stage.fit.p, test)[0]) / test.sigma_px[:, None]
    d = np.sum(r**2, 1) / max(1.0, stage.fit.chi2_dof)
    return test.subset(np.log(len(test)) - 0.5 * d >= np.log(alpha))


def test_errors(stage: Stage, test: Observations) -> tuple[dict, dict]:
    test = screened(stage, test)
    if not len(test):
        return {}, {}
    m = angular_distance_errors(stage.model, stage.fit.p, test)
    return m["intra_fov_rad"], m["inter_fov_rad"]


def summary(stage: Stage, test: Observations) -> dict[str, Any]:
    intra, inter = test_errors(stage, test)
    return {"effects": [e.id for e in stage.effects], "residual_rms_px": stage.fit.rms_px, "chi2": stage.fit.chi2,
            "dof": stage.fit.dof, "chi2_dof": stage.fit.chi2_dof, "intra_fov_rad": intra, "inter_fov_rad": inter}


# --------------------------------------------------------------------------------------------------
# Candidates
# --------------------------------------------------------------------------------------------------
def candidates(problem: Problem, stage: Stage, factories: dict[str, Any]) -> tuple[list[Candidate], dict[str, dict]]:
    """The candidates of one forward step, and the period scans of the encoder axes."""
    have = {e.id for e in stage.effects}
    out: list[Candidate] = []
    scans: dict[str, dict] = {}
    r = normalised_residuals(stage)
    Q = structure.projector(stage.fit.jac)
    for eid in sorted(factories):
        if eid in have:
            continue
        if eid == "encoder_periodic_error":
            for k, axis in enumerate(("outer", "middle", "inner")):
                scan = structure.period_scan(stage.model, stage.fit.p, stage.obs, r, Q, weights(stage.obs), k)
                if scan is None:
                    continue
                scans[axis] = scan
                eff = factories[eid](axis=axis, period_deg=scan["period_deg"])
                amp, ph = scan["amplitude"], scan["phase"]
                out.append(Candidate(eff, scan["n_independent"], {f"{eid}.amplitude": amp or 1e-7, f"{eid}.phase": ph}))
        else:
            out.append(Candidate(factories[eid]()))
    return out, scans


def log_sf(stat: float, dof: int) -> float:
    from scipy.stats import chi2

    return float(chi2.logsf(stat, dof)) if dof else 0.0


def score(problem: Problem, stage: Stage, cand: Candidate, test: Observations, alpha: float) -> None:
    """Fit one candidate on top of ``stage`` and fill in its statistics."""
    if cand.effect.id == "outliers":
        _score_outliers(problem, stage, cand, test, alpha)
        return
    try:
        cs = fit_stage(problem, stage.effects + [cand.effect], stage.obs, (stage.model, stage.fit.p), cand.init,
                       screens_outliers=stage.screens_outliers)
    except UndeterminedParametersError as exc:
        cand.status, cand.dof = f"undetermined: {', '.join(exc.names)}", 0
        cand.log_p = 0.0
        return
    cand.stage = cs
    cand.dof = len(cs.free) - len(stage.free)
    cand.delta_chi2 = stage.fit.chi2 - cs.fit.chi2
    stat = max(cand.delta_chi2, 0.0) / max(1.0, cs.fit.chi2_dof)
    lp = log_sf(stat, cand.dof)
    if cand.trials > 1:  # max of a scan over M independent periods: p = 1 − (1 − p₁)^M (≈ M p₁ when small)
        p1 = float(np.exp(lp))
        lp = float(np.log(-np.expm1(cand.trials * np.log1p(-p1)))) if 1e-12 < p1 < 1 else min(0.0, np.log(cand.trials) + lp)
    cand.log_p = lp
    cand.test = test_errors(cs, test)


def _point_chi2(stage: Stage) -> np.ndarray:
    r = normalised_residuals(stage).reshape(-1, 2)
    return np.sum(r**2, 1) / max(1.0, _robust_scale(r))


def _robust_scale(r: np.ndarray) -> float:
    """χ²/dof of the bulk of the points (median-based), immune to a few gross errors."""
    return float(np.median(np.sum(r**2, 1)) / np.log(4.0))  # median of χ²₂ is 2 ln 2


def _score_outliers(problem: Problem, stage: Stage, cand: Candidate, test: Observations, alpha: float) -> None:
    d = _point_chi2(stage)
    n = len(d)
    cand.dof, cand.trials = 0, float(n)
    cand.log_p = float(min(0.0, np.log(n) - 0.5 * d.max()))  # Bonferroni over the points, χ²₂ tail exp(−d/2)
    keep = np.ones(n, bool)
    current = stage
    for _ in range(5):
        bad = np.log(n) - 0.5 * _point_chi2(current) < np.log(alpha)
        if not bad.any():
            break
        trial = keep.copy()
        trial[np.flatnonzero(keep)[bad]] = False
        try:
            current_next = fit_stage(problem, stage.effects, stage.obs.subset(trial), (current.model, current.fit.p))
        except UndeterminedParametersError:
            # a gross outlier bends the fit so far that its neighbours lie beyond the bound too, and rejecting
            # them all leaves a FOV undetermined: reject the worst point only, refit, and look again
            trial = keep.copy()
            trial[np.flatnonzero(keep)[np.argmax(_point_chi2(current))]] = False
            current_next = fit_stage(problem, stage.effects, stage.obs.subset(trial), (current.model, current.fit.p))
        keep, current = trial, current_next
    cand.rejected = ~keep
    current.screens_outliers = True
    cand.stage = current
    cand.delta_chi2 = stage.fit.chi2 - current.fit.chi2
    cand.dof = int((~keep).sum())
    cand.test = test_errors(current, test)


# --------------------------------------------------------------------------------------------------
# Observability of the effects not named
# --------------------------------------------------------------------------------------------------
def probe(effect: Effect, model: MultiFovModel, p: np.ndarray, obs: Observations) -> tuple[np.ndarray, dict[str, float]]:
    """Signature columns (2n, k) of an effect at its stated magnitude (unweighted px) and its truth values."""
    stated = effect.stated() if hasattr(effect, "stated") else {}
    if effect.id == "encoder_periodic_error":
        k = ("outer", "middle", "inner").index(effect.settings["axis"])
        sens = structure.axis_sensitivity(model, p, obs, k)
        x = effect.omega * np.deg2rad(obs.angles_deg[:, k])
        amp = stated["amplitude"]
        cols = np.column_stack([(sens * np.sin(x)[:, None]).ravel(), (sens * np.cos(x)[:, None]).ravel()]) * amp
        return cols, {f"{effect.id}.amplitude": amp, f"{effect.id}.phase": 0.0}
    keys = effect.fit_keys(model.layout, model.geometry)
    J = model.predict(p, obs, jac=True)[1].reshape(2 * len(obs), -1)
    mags = np.array([stated[k.split(".", 1)[1].split("[")[0]] for k in keys])
    return J[:, [model.layout.index[k] for k in keys]] * mags, dict(zip(keys, mags))


def observability(problem: Problem, stage: Stage, test: Observations, factories: dict[str, Any], alpha: float,
                  family: int, alternatives: bool = True) -> list[dict[str, Any]]:
    """Detectability at the stated magnitude of each effect not in the model, bias it hides, tracks that reveal it."""
    from scipy.stats import chi2, ncx2

    have = {e.id for e in stage.effects}
    out = []
    for eid in sorted(factories):
        if eid in have or eid == "outliers":
            continue
        axes = ("outer", "middle", "inner") if eid == "encoder_periodic_error" else (None,)
        for axis in axes:
            eff = factories[eid](axis=axis, period_deg=STATED_PERIOD_DEG[axis]) if axis else factories[eid]()
            row = _detectability(problem, stage, eff, stage.obs, alpha, family)
            row.update({"effect": eid, "settings": dict(eff.settings), "stated": eff.stated(),
                        "reveal_hint": eff.reveal})
            row["hidden_bias"] = _hidden_bias(problem, stage, eff, test)
            if alternatives and (row["unobservable"] or row["partly_unobservable"]):
                row["alternative_tracks"] = [
                    {"track": name, **{k: v for k, v in _detectability(problem, stage, eff, alt, alpha, family).items()
                                       if k in ("power_max", "power_min", "noncentrality_max")}}
                    for name, alt in alternative_tracks(stage, problem.geometry).items()]
                row["revealed_by"] = [a["track"] for a in row["alternative_tracks"] if a["power_max"] >= 0.9]
            out.append(row)
    del chi2, ncx2
    return out


def _ext_model(stage: Stage, eff: Effect) -> tuple[MultiFovModel, np.ndarray]:
    model = MultiFovModel(stage.model.geometry, stage.effects + [eff])
    return model, transfer(stage.model, stage.fit.p, model)


def _detectability(problem: Problem, stage: Stage, eff: Effect, obs: Observations, alpha: float, family: int) -> dict:
    from scipy.stats import chi2, ncx2

    model, p = _ext_model(stage, eff)
    w = weights(obs)
    J = model.predict(p, obs, jac=True)[1].reshape(2 * len(obs), -1)
    JB = J[:, [model.layout.index[k] for k in stage.free]] * w[:, None]
    cols = probe(eff, model, p, obs)[0] * w[:, None]
    Q = structure.projector(JB)
    W = cols - Q @ (Q.T @ cols)
    s = np.linalg.svd(W, compute_uv=False)
    k = W.shape[1]
    crit = chi2.isf(alpha / max(family, 1), k)
    lam_max, lam_min = float(s.max() ** 2), float(s.min() ** 2)
    power = lambda lam: float(ncx2.sf(crit, k, max(lam, 1e-12)))  # noqa: E731
    pmax, pmin = power(lam_max), power(lam_min)
    return {"dof": k, "noncentrality_max": lam_max, "noncentrality_min": lam_min, "power_max": pmax,
            "power_min": pmin, "visible_fraction": float(np.linalg.norm(W) / max(np.linalg.norm(cols), 1e-300)),
            "unobservable": pmax < 0.5, "partly_unobservable": pmin < 0.5 <= pmax}


def _hidden_bias(problem: Problem, stage: Stage, eff: Effect, test: Observations) -> dict[str, Any]:
    """Section-6 errors (rad) of the base parameters absorbing the effect at its stated magnitude, against the truth."""
    model, p = _ext_model(stage, eff)
    values = probe(eff, model, p, stage.obs)[1]
    p_true = p.copy()
    for k, v in values.items():
        p_true[model.layout.index[k]] = v
    obs = stage.obs
    w = weights(obs)
    d_uv = (model.predict(p_true, obs)[0] - stage.model.predict(stage.fit.p, obs)[0]).ravel() * w
    idx = [stage.model.layout.index[k] for k in stage.free]
    JB = stage.model.predict(stage.fit.p, obs, jac=True)[1].reshape(2 * len(obs), -1)[:, idx] * w[:, None]
    dp, *_ = np.linalg.lstsq(JB, d_uv, rcond=None)
    p_b = stage.fit.p.copy()
    p_b[idx] += dp
    resid = d_uv - JB @ dp
    out: dict[str, Any] = {"residual_rms_px": float(np.sqrt(np.mean((resid / w).reshape(-1, 2) ** 2) * 2))}
    if len(test):
        t = test.subset(np.ones(len(test), bool))
        t.uv_px = model.predict(p_true, test)[0]
        m = angular_distance_errors(stage.model, p_b, t, reference=(model, p_true))
        out["intra_fov_rad"] = max(m["intra_fov_rad"].values(), default=0.0)
        out["inter_fov_rad"] = max(m["inter_fov_rad"].values(), default=0.0)
    return out


def alternative_tracks(stage: Stage, geometry: Geometry) -> dict[str, Observations]:
    """The calibration points re-planned: shuffled order, revisits, four inner-axis stations per FOV."""
    obs = stage.obs
    rng = np.random.default_rng(0)
    out: dict[str, Observations] = {}
    t = obs.t_s.copy()
    for f in np.unique(obs.fov):
        rows = np.flatnonzero(obs.fov == f)
        t[rows] = t[rows][rng.permutation(len(rows))]
    out["shuffled order"] = Observations(obs.fov, obs.angles_deg, t, sigma_px=obs.sigma_px, t0_fov=obs.t0_fov)
    extra = []
    for f in np.unique(obs.fov):
        rows = np.flatnonzero(obs.fov == f)
        pick = rows[np.linspace(0, len(rows) - 1, max(3, len(rows) // 10)).astype(int)]
        dt = np.median(np.diff(np.sort(obs.t_s[rows]))) if len(rows) > 1 else 1.0
        extra.append((pick, obs.t_s[rows].max() + dt * (1 + np.arange(len(pick)))))
    pick = np.concatenate([e[0] for e in extra])
    out["revisits at the end of each FOV"] = Observations(
        np.concatenate([obs.fov, obs.fov[pick]]), np.concatenate([obs.angles_deg, obs.angles_deg[pick]]),
        np.concatenate([obs.t_s, np.concatenate([e[1] for e in extra])]),
        sigma_px=np.concatenate([obs.sigma_px, obs.sigma_px[pick]]), t0_fov=obs.t0_fov)
    stations = _inner_stations(stage, geometry, (90.0, 180.0, 270.0))
    if stations is not None:
        out["4 inner-axis stations per FOV"] = stations
    return out


def _inner_stations(stage: Stage, geometry: Geometry, offsets_deg: Sequence[float]) -> Observations | None:
    """The points repeated with the inner axis turned by each offset, outer/middle re-solved to keep the
    star where it was in the FOV (nominal x, y, z chain only); points leaving the image are dropped."""
    from metrostand.plugins.multifov import rotations as rz

    if not np.allclose(geometry.axes, np.eye(3)):
        return None
    obs, model, p = stage.obs, stage.model, stage.fit.p
    v = model.star_direction(p)
    th = np.deg2rad(obs.angles_deg)
    vp = np.einsum("nji,j->ni", rz.rot(np.eye(3)[0], th[:, 0]) @ rz.rot(np.eye(3)[1], th[:, 1]) @ rz.rot(np.eye(3)[2], th[:, 2]), v)
    parts = [obs.angles_deg]
    for off in offsets_deg:
        inner = th[:, 2] + np.deg2rad(off)
        b = np.einsum("nij,nj->ni", rz.rot(np.eye(3)[2], inner), vp)
        psi, rho = np.arctan2(b[:, 2], b[:, 0]), np.hypot(b[:, 0], b[:, 2])
        acos = np.arccos(np.clip(v[0] / rho, -1, 1))
        mid = np.where(np.abs(_wrap(psi + acos)) < np.abs(_wrap(psi - acos)), psi + acos, psi - acos)
        c = np.einsum("nij,nj->ni", rz.rot(np.eye(3)[1], mid), b)
        outer = np.arctan2(v[2], v[1]) - np.arctan2(c[:, 2], c[:, 1])
        parts.append(np.rad2deg(np.column_stack([_wrap(outer), _wrap(mid), inner])))
    k = len(parts)
    alt = Observations(np.tile(obs.fov, k), np.concatenate(parts), np.tile(obs.t_s, k),
                       sigma_px=np.tile(obs.sigma_px, k), t0_fov=obs.t0_fov)
    uv = model.predict(p, alt)[0]
    inside = np.all((uv >= 0) & (uv < np.asarray(geometry.image_size_px)), axis=1)
    return alt.subset(inside)


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


# --------------------------------------------------------------------------------------------------
# The diagnosis
# --------------------------------------------------------------------------------------------------
@dataclass
class Diagnosis:
    """The result: the JSON dict plus the fitted stages for plots."""

    result: dict[str, Any]
    baseline: Stage
    extended: Stage
    scans: dict[str, dict]
    test: Observations


def diagnose(problem: Problem, *, alpha: float = 0.01, max_effects: int = 6, effects: Sequence[str] | None = None,
             alternatives: bool = True) -> Diagnosis:
    from scipy.stats import chi2 as chi2_dist

    t_start = time.perf_counter()
    factories = registry_effects()
    if effects is not None:
        factories = {k: v for k, v in factories.items() if k in effects}
    cal, test = problem.obs.subset(~problem.obs.test), problem.obs.subset(problem.obs.test)
    base = fit_base(problem, cal)
    r = normalised_residuals(base)
    chi2_test = {"chi2": base.fit.chi2, "dof": base.fit.dof, "chi2_dof": base.fit.chi2_dof,
                 "p_value": float(chi2_dist.sf(base.fit.chi2, base.fit.dof)),
                 "sigma_px": problem.centroid_sigma_px, "sigma_source": problem.sigma_source}
    chi2_test["consistent"] = chi2_test["p_value"] > alpha
    tests = structure.residual_tests(base.model, base.fit.p, cal, r, base.fit.jac, weights(cal), max(1.0, base.fit.chi2_dof))
    scans: list[dict[str, dict]] = []  # the encoder period scans of each step

    def fitted(stage: Stage) -> list[Candidate]:
        cands, step_scans = candidates(problem, stage, factories)
        scans.append(step_scans)
        for c in cands:
            score(problem, stage, c, test, alpha)
        return cands

    sel = forward_select(base, fitted, lambda stage, c: c.stage, alpha=alpha, max_steps=max_effects)
    stage, family = sel.model, sel.family
    table = [_candidate_row(s, len(cal)) for s in sel.table]
    causes = [_cause(s, tests) for s in sel.chosen]
    result = {
        "format": "multifov-diagnosis/1",
        "name": problem.name,
        "n_points": {"cal": int(len(cal)), "test": int(len(test))},
        "chi2_test": chi2_test,
        "residual_tests": [t.to_json() for t in tests],
        "baseline": summary(base, test),
        "extended": summary(stage, test),
        "causes": causes,
        "candidates": table,
        "selection": {"alpha": alpha, "test": "likelihood ratio (Δχ² / max(1, χ²/dof)), Bonferroni over the candidates of each step",
                      "family_size_last_step": family},
    }
    obs_rows = observability(problem, stage, test, factories, alpha, family, alternatives)
    result["observability"] = obs_rows
    result["unobservable"] = sorted({r_["effect"] for r_ in obs_rows if r_["unobservable"]})
    result["solver"] = {"seconds": time.perf_counter() - t_start}
    return Diagnosis(result, base, stage, scans[0] if scans else {}, test)


def _mean(d: dict) -> float | None:
    return float(np.sqrt(np.mean(np.square(list(d.values()))))) if d else None


def _candidate_row(s: Scored[Stage, Candidate], n: int) -> dict[str, Any]:
    c, log_adj = s.candidate, s.log_p_adjusted
    row: dict[str, Any] = {"step": s.step, "effect": c.effect.id, "settings": _jsonable(c.effect.settings),
                           "status": c.status, "dof": c.dof, "delta_chi2": c.delta_chi2,
                           "p_value": float(np.exp(c.log_p)), "log10_p": c.log_p / np.log(10),
                           "p_adjusted": float(np.exp(log_adj)), "trials": c.trials}
    if c.effect.id != "outliers" and c.stage is not None:
        row["delta_aic"] = c.delta_chi2 - 2 * c.dof
        row["delta_bic"] = c.delta_chi2 - c.dof * np.log(2 * n)
        row["chi2_dof"] = c.stage.fit.chi2_dof
    if c.test is not None:
        row["test_intra_fov_rad"], row["test_inter_fov_rad"] = _mean(c.test[0]), _mean(c.test[1])
    return row


EVIDENCE_VARIABLE = {
    "axis_nonorthogonality": "image_position", "encoder_periodic_error": None, "radial_distortion_high_order": "radius",
    "detector_tilt": "image_position", "centroid_pixel_phase": "subpixel_phase", "focal_drift": "time",
    "star_simulator_drift": "time", "outliers": None,
}


def _cause(s: Scored[Stage, Candidate], tests: list) -> dict[str, Any]:
    c, stage, log_adj = s.candidate, s.current, s.log_p_adjusted
    cs = c.stage
    params: dict[str, Any] = {}
    if c.effect.id == "outliers":
        bad = np.flatnonzero(c.rejected)
        params["n_rejected"] = {"value": int(len(bad)), "sigma": None}
        rejected = [{"fov": int(stage.obs.fov[i]), "point": int(stage.obs.point[i])} for i in bad]
        evidence = (f"largest point χ² {float(_point_chi2(stage).max()):.1f} (2 dof) beyond the Bonferroni bound over "
                    f"{len(stage.obs)} points; rejected {len(bad)} point(s)")
        return {"effect": c.effect.id, "settings": _jsonable(c.effect.settings), "parameters": params,
                "evidence": evidence, "p_adjusted": float(np.exp(log_adj)), "rejected": rejected,
                "delta_chi2": c.delta_chi2}
    keys = effect_keys([c.effect], cs.model.layout, cs.model.geometry)
    for k in keys:
        i = cs.model.layout.index[k]
        params[k.split(".", 1)[1]] = {"value": float(cs.fit.p[i]), "sigma": float(cs.fit.sigma[i]),
                                      "unit": cs.model.layout.specs[i].unit}
    if c.effect.id == "encoder_periodic_error":
        from metrostand.plugins.effects.encoder_periodic_error import normalise

        a, ph = normalise(params["amplitude"]["value"], params["phase"]["value"])
        params["amplitude"]["value"], params["phase"]["value"] = a, ph
        sig = _with_period_uncertainty(cs, c.effect)
        for name in ("amplitude", "phase"):
            params[name]["sigma"] = sig[f"{c.effect.id}.{name}"]
        params["period_deg"] = {"value": float(c.effect.settings["period_deg"]), "sigma": sig["period_deg"],
                                "unit": "deg", "setting": True}
        var = f"{c.effect.settings['axis']}_angle"
    else:
        var = EVIDENCE_VARIABLE.get(c.effect.id)
    evidence = (f"Δχ² = {c.delta_chi2:.1f} on {c.dof} dof, adjusted p = {np.exp(log_adj):.2g} "
                f"(log10 {log_adj / np.log(10):.1f}); χ²/dof {stage.fit.chi2_dof:.3f} → {cs.fit.chi2_dof:.3f}")
    match = [t for t in tests if t.variable == var]
    if match:
        evidence += f"; base-model residuals vs {var}: p = {match[0].p_value:.2g}"
    return {"effect": c.effect.id, "settings": _jsonable(c.effect.settings), "parameters": params, "evidence": evidence,
            "delta_chi2": c.delta_chi2, "dof": c.dof, "p_adjusted": float(np.exp(log_adj)),
            "gain": {"residual_rms_px": [stage.fit.rms_px, cs.fit.rms_px], "chi2_dof": [stage.fit.chi2_dof, cs.fit.chi2_dof]}}


def _with_period_uncertainty(cs: Stage, eff: Effect) -> dict[str, float]:
    """1σ of the fitted parameters with the encoder's period (a setting found by the scan) as one more
    unknown: the phase is referred to θ = 0, far from the swept angles, so it and the period correlate."""
    period = float(eff.settings["period_deg"])
    h = period * 1e-6
    w = weights(cs.obs)
    pred = []
    for sgn in (1, -1):
        e2 = type(eff)(axis=eff.settings["axis"], period_deg=period + sgn * h)
        m2 = MultiFovModel(cs.model.geometry, [e2 if e is eff else e for e in cs.effects])
        pred.append(m2.predict(cs.fit.p, cs.obs)[0].ravel())
    col = (pred[0] - pred[1]) / (2 * h) * w
    J = np.column_stack([cs.fit.jac, col])
    norm = np.linalg.norm(J, axis=0)
    cov = np.linalg.inv((J / norm).T @ (J / norm)) / np.outer(norm, norm) * cs.fit.chi2_dof
    sig = np.sqrt(np.abs(np.diag(cov)))
    out = dict(zip(cs.free, sig[:-1].tolist()))
    out["period_deg"] = float(sig[-1])
    return out


def _jsonable(d: dict) -> dict:
    return {k: (float(v) if isinstance(v, (np.floating, float)) else v) for k, v in d.items()}
