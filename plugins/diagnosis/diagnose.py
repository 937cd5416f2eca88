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
from typing import Any, Callable, Sequence, TypeVar

import numpy as np

from metrostand.plugins.multifov import rotations as rz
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
    scan: dict | None = None  # encoder: the period scan that placed it (aliases, band)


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
    have = {e.id for e in stage.effects} | ({"outliers"} if stage.screens_outliers else set())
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
                out.append(Candidate(eff, scan["n_independent"], {f"{eid}.amplitude": amp or 1e-7, f"{eid}.phase": ph},
                                     scan=scan))
        else:
            out.append(Candidate(factories[eid]()))
    return out, scans


def log_sf(stat: float, dof: int) -> float:
    from scipy.stats import chi2

    if not dof:
        return 0.0
    lp = float(chi2.logsf(stat, dof))
    if np.isfinite(lp):
        return lp
    from scipy.special import gammaln  # far tail: ln Q(k/2, x/2) ≈ −x/2 + (k/2 − 1) ln(x/2) − ln Γ(k/2)

    return float(-stat / 2 + (dof / 2 - 1) * np.log(stat / 2) - gammaln(dof / 2))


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
    if cand.effect.id == "encoder_periodic_error":
        cs = _refine_period(problem, stage, cand, cs)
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


def _period_column(cs: Stage, eff: Effect, h_rel: float = 1e-6) -> np.ndarray:
    """Weighted ∂(u, v)/∂period (2n,) of a fitted stage's encoder effect, by central differences."""
    period = float(eff.settings["period_deg"])
    h = period * h_rel
    pred = []
    for sgn in (1, -1):
        e2 = type(eff)(axis=eff.settings["axis"], period_deg=period + sgn * h)
        m2 = MultiFovModel(cs.model.geometry, [e2 if e is eff else e for e in cs.effects])
        pred.append(m2.predict(cs.fit.p, cs.obs)[0].ravel())
    return (pred[0] - pred[1]) / (2 * h) * weights(cs.obs)


PERIOD_STEPS = 3  # Gauss–Newton steps on the period: the scan's linear estimate is biased by other structure


def _refine_period(problem: Problem, stage: Stage, cand: Candidate, cs: Stage) -> Stage:
    """The candidate refitted at the period that minimises χ² jointly with everything else (the period is a
    setting: one Gauss–Newton step on it per refit, while the step exceeds a tenth of its σ)."""
    for _ in range(PERIOD_STEPS):
        eff = cand.effect
        J = np.column_stack([cs.fit.jac, _period_column(cs, eff)])
        norm = np.linalg.norm(J, axis=0)
        sol, *_ = np.linalg.lstsq(J / norm, normalised_residuals(cs), rcond=None)
        step = float(sol[-1] / norm[-1])
        cov = np.linalg.pinv((J / norm).T @ (J / norm))[-1, -1] / norm[-1] ** 2 * max(1.0, cs.fit.chi2_dof)
        period = float(eff.settings["period_deg"])
        if not abs(step) > 0.1 * np.sqrt(cov) or not 0 < period + step:
            break
        new = type(eff)(axis=eff.settings["axis"], period_deg=period + step)
        init = {k: cs.fit.p[cs.model.layout.index[k]] for k in (f"{eff.id}.amplitude", f"{eff.id}.phase")}
        try:
            refit = fit_stage(problem, stage.effects + [new], stage.obs, (cs.model, cs.fit.p), init,
                              screens_outliers=stage.screens_outliers)
        except UndeterminedParametersError:
            break
        if refit.fit.chi2 >= cs.fit.chi2:
            break
        cand.effect, cs = new, refit
    return cs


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

    def take(stage: Stage, c: Candidate) -> Stage | None:
        """The candidate's model, if it explains the structure in its own variable (else it is only the
        nearest catalogue effect to something else, and is refused)."""
        return c.stage if explains(stage, c, alpha, len(tests)) else None

    sel = forward_select(base, fitted, take, alpha=alpha, max_steps=max_effects)
    stage, family = sel.model, sel.family
    table = [_candidate_row(s, len(cal)) for s in sel.table]
    causes = [_cause(s, tests) for s in sel.chosen]
    check = consistency(stage, alpha)
    backward = [] if check["consistent"] else backward_elimination(problem, stage, sel.chosen, alpha)
    for c, b in zip(causes, backward or [None] * len(causes)):
        c["provisional"] = bool(b is not None and not b["survives"])
        if b is not None:
            c["backward"] = b
    result = {
        "format": "multifov-diagnosis/1",
        "name": problem.name,
        "n_points": {"cal": int(len(cal)), "test": int(len(test))},
        "chi2_test": chi2_test,
        "residual_tests": [t.to_json() for t in tests],
        "baseline": summary(base, test),
        "extended": {**summary(stage, test), **{k: v for k, v in check.items() if k != "tests_"}},
        "causes": causes,
        "unexplained": None if check["consistent"] else unexplained(stage, check, test),
        "aliases": [alias_block(stage, problem.geometry, s.candidate, alpha) for s in sel.chosen
                    if s.candidate.scan is not None and len(s.candidate.scan["aliases"]) > 1],
        "candidates": table,
        "selection": {"alpha": alpha, "test": "likelihood ratio (Δχ² / max(1, χ²/dof)), Bonferroni over the candidates of each step",
                      "family_size_last_step": family,
                      "acceptance": "a significant candidate is taken only if the residual test of its own variable passes after it",
                      "backward_elimination": backward},
    }
    obs_rows = observability(problem, stage, test, factories, alpha, family, alternatives)
    result["observability"] = obs_rows
    result["unobservable"] = sorted({r_["effect"] for r_ in obs_rows if r_["unobservable"]})
    result["solver"] = {"seconds": time.perf_counter() - t_start}
    return Diagnosis(result, base, stage, scans[0] if scans else {}, test)


# --------------------------------------------------------------------------------------------------
# After the selection: is the extended model consistent, what is left unexplained, which periods alias
# --------------------------------------------------------------------------------------------------
def stage_tests(stage: Stage, only: set[str] | None = None) -> list[structure.StructureTest]:
    """The residual-structure tests of a fitted stage (scaled by its χ²/dof when above 1)."""
    return structure.residual_tests(stage.model, stage.fit.p, stage.obs, normalised_residuals(stage), stage.fit.jac,
                                    weights(stage.obs), max(1.0, stage.fit.chi2_dof), only)


def _variable(c: Candidate) -> str | None:
    if c.effect.id == "encoder_periodic_error":
        return f"{c.effect.settings['axis']}_angle"
    return EVIDENCE_VARIABLE.get(c.effect.id)


LEFT_FRACTION = 0.1  # an effect explains its variable if what it leaves there is below a tenth of what it takes
EXCESS_FRACTION = 0.1  # ... and if it takes at least a tenth of the current model's excess χ² (χ² − dof)


def explains(current: Stage, c: Candidate, alpha: float, n_tests: int) -> bool:
    """Whether a fitted candidate explains structure rather than nibbling at something else: it takes at least
    :data:`EXCESS_FRACTION` of the current model's excess χ², and on the candidate model the test of the
    variable it is evidence for passes (at α / number of tests) or what is left there (another effect's
    structure in the same variable, a slightly wrong setting) is below :data:`LEFT_FRACTION` of the χ² it
    took. The nearest catalogue effect to something outside the catalogue takes a part of it and leaves a
    comparable part. Outliers (no variable) must strike at random, not in runs (:func:`_clustered`)."""
    if c.stage is None:
        return False
    excess = current.fit.chi2 - current.fit.dof
    if excess > 0 and c.delta_chi2 < EXCESS_FRACTION * excess:
        return False
    if c.effect.id == "outliers":
        return not _clustered(current.obs, c.rejected)
    var = _variable(c)
    if var is None:
        return True
    taken = max(c.delta_chi2, 0.0) / max(1.0, c.stage.fit.chi2_dof)
    return all(t.p_value >= alpha / n_tests or t.statistic < LEFT_FRACTION * taken for t in stage_tests(c.stage, {var}))


def _clustered(obs: Observations, rejected: np.ndarray | None) -> bool:
    """Whether rejected points come in runs (half or more have a rejected neighbour in time within their FOV):
    gross errors strike at random; a run of them is a structure in time the model misses."""
    if rejected is None or rejected.sum() < 2:
        return False
    order = np.lexsort((obs.t_s, obs.fov))
    bad, fov = rejected[order], obs.fov[order]
    same = fov[1:] == fov[:-1]
    pair = bad[1:] & bad[:-1] & same
    neighbour = np.zeros(len(bad), bool)
    neighbour[1:] |= pair
    neighbour[:-1] |= pair
    return bool(neighbour[bad].mean() >= 0.5)


def chi2_dof_band(dof: int, alpha: float) -> list[float]:
    """The two-sided (1 − α) band of χ²/dof on ``dof`` degrees of freedom."""
    from scipy.stats import chi2

    return [float(chi2.ppf(alpha / 2, dof) / dof), float(chi2.isf(alpha / 2, dof) / dof)]


T = TypeVar("T")


def failing_tests(tests: Sequence[T], alpha: float, p_value: Callable[[T], float] = lambda t: t.p_value) -> list[T]:
    """The residual tests that fail at α / number of tests (Bonferroni over ``tests``), worst (least p) first;
    ``p_value(test)`` reads a test's p value (a :class:`~.structure.StructureTest`'s attribute by default)."""
    return sorted((t for t in tests if p_value(t) < alpha / len(tests)), key=p_value)


def refit_row(effect: str, delta_chi2: float, chi2_dof: float, dof: int, causes: int, alpha: float) -> dict[str, Any]:
    """A cause's row of the backward step: the refit without it raised χ² by ``delta_chi2`` on its ``dof``
    parameters; scaled by max(1, χ²/dof) of the full model, Bonferroni over ``causes``, it survives below α."""
    from scipy.stats import chi2

    stat = max(delta_chi2, 0.0) / max(1.0, chi2_dof)
    p_adj = min(1.0, float(chi2.sf(stat, dof)) * causes) if dof else 1.0
    return {"effect": effect, "delta_chi2": delta_chi2, "dof": dof, "p_adjusted": p_adj, "survives": p_adj < alpha}


def consistency(stage: Stage, alpha: float) -> dict[str, Any]:
    """The base model's tests on a fitted stage: χ²/dof inside its two-sided (1 − α) band and no residual
    test failing at α / number of tests; the failing tests (with the size of their structure, px) and the
    variable the worst of them points at."""
    from scipy.stats import chi2

    fit = stage.fit
    band = chi2_dof_band(fit.dof, alpha)
    tests = stage_tests(stage)
    failing = failing_tests(tests, alpha)
    in_band = band[0] <= fit.chi2_dof <= band[1]
    return {"consistent": bool(in_band and not failing), "chi2_dof_band": band, "chi2_in_band": bool(in_band),
            "p_value": float(chi2.sf(fit.chi2, fit.dof)), "residual_tests": [t.to_json() for t in tests],
            "failing_tests": [{"variable": t.variable, "statistic": t.statistic, "dof": t.dof, "p_value": t.p_value,
                               "size_px": t.size_px} for t in failing],
            "variable": failing[0].variable if failing else None,
            "structure_px": failing[0].size_px if failing else None, "tests_": failing}


def backward_elimination(problem: Problem, stage: Stage, chosen: list, alpha: float) -> list[dict[str, Any]]:
    """Each named cause refitted out of the final model with the others kept (joint refit): its Δχ² / max(1,
    χ²/dof) on its parameters, Bonferroni over the causes. A cause that no longer holds is provisional."""
    out = []
    n = max(len(chosen), 1)
    for s in chosen:
        eff = s.candidate.effect
        if eff.id == "outliers":
            out.append({"effect": eff.id, "survives": True, "note": "a robust mode, not refitted"})
            continue
        rest = [e for e in stage.effects if e is not eff]
        try:
            without = fit_stage(problem, rest, stage.obs, (stage.model, stage.fit.p), screens_outliers=stage.screens_outliers)
        except UndeterminedParametersError:
            out.append({"effect": eff.id, "survives": False, "note": "the model without it is undetermined"})
            continue
        out.append(refit_row(eff.id, without.fit.chi2 - stage.fit.chi2, stage.fit.chi2_dof,
                             len(stage.free) - len(without.free), n, alpha))
    return out


def unexplained(stage: Stage, check: dict[str, Any], test: Observations) -> dict[str, Any]:
    """What no catalogue effect explains: the failing test, the size of its structure and the calibration bias
    it could hide (the structure's part the free parameters absorb, as section-6 errors on the test points)."""
    worst = check["tests_"][0] if check["tests_"] else None
    out: dict[str, Any] = {"variable": worst.variable if worst else None,
                           "test": check["failing_tests"][0] if worst else None,
                           "structure_px": worst.size_px if worst else None,
                           "chi2_dof": stage.fit.chi2_dof, "chi2_dof_band": check["chi2_dof_band"]}
    if worst is None or worst.signal is None:
        out["note"] = "χ²/dof outside its band with no residual test pointing at a variable: noise σ wrong?"
        return out
    idx = [stage.model.layout.index[k] for k in stage.free]
    dp, *_ = np.linalg.lstsq(stage.fit.jac, worst.signal, rcond=None)  # the part of it the fit absorbed
    p_b = stage.fit.p.copy()
    p_b[idx] += dp
    pts = test if len(test) else stage.obs
    t = pts.subset(np.ones(len(pts), bool))
    t.uv_px = stage.model.predict(stage.fit.p, pts)[0]
    m = angular_distance_errors(stage.model, p_b, t, reference=(stage.model, stage.fit.p))
    out["hidden_bias"] = {"intra_fov_rad": max(m["intra_fov_rad"].values(), default=0.0),
                          "inter_fov_rad": max(m["inter_fov_rad"].values(), default=0.0),
                          "absorbed_px": float(np.sqrt(np.mean(((stage.fit.jac @ dp) / weights(stage.obs)) ** 2)))}
    return out


SEPARATION_POWER = 0.9  # aliases count as separated when the worst pair is told apart with this power


def alias_block(stage: Stage, geometry: Geometry, cand: Candidate, alpha: float) -> dict[str, Any]:
    """The periods an encoder cause cannot be told from, and the added stations or steps that would separate
    them: the points repeated with the axis turned by a fraction of its step (inner axis: stations in between,
    outer/middle re-solved to keep the star in the FOV; outer/middle: the sweep shifted), linearised at the fit.
    λ of a pair: the χ² left when one period's fitted error is fitted by the other's (base Jacobian removed)."""
    from scipy.stats import chi2, ncx2

    scan, eff = cand.scan, cand.effect
    k = ("outer", "middle", "inner").index(eff.settings["axis"])
    a = stage.model.layout.index
    amp, ph = stage.fit.p[a[f"{eff.id}.amplitude"]], stage.fit.p[a[f"{eff.id}.phase"]]
    periods = [al["period_deg"] for al in scan["aliases"]]
    named = float(eff.settings["period_deg"])  # refined by the fit: near one of the scan's aliases
    others = [P for P in periods if P is not min(periods, key=lambda q: abs(1 / q - 1 / named))]
    crit = chi2.isf(alpha, 1)

    def separation(obs: Observations) -> float:
        base = MultiFovModel(geometry, [e for e in stage.effects if e is not eff])
        pb = transfer(stage.model, stage.fit.p, base)
        w = weights(obs)
        J = base.predict(pb, obs, jac=True)[1].reshape(2 * len(obs), -1)
        free = [base.layout.index[key] for key in stage.free if key in base.layout.index]
        Q = structure.projector(J[:, free] * w[:, None])
        sens = structure.axis_sensitivity(base, pb, obs, k) * w.reshape(-1, 2)
        th = 2 * np.pi * obs.angles_deg[:, k]
        x = th / named + ph
        target = (sens * (amp * np.sin(x))[:, None]).ravel()
        target -= Q @ (Q.T @ target)
        lam = np.inf
        for P in others:
            X = np.column_stack([(sens * np.sin(th / P)[:, None]).ravel(), (sens * np.cos(th / P)[:, None]).ravel()])
            X -= Q @ (Q.T @ X)
            c, *_ = np.linalg.lstsq(X, target, rcond=None)
            lam = min(lam, float(np.sum((target - X @ c) ** 2)))
        return lam

    rows = []
    step = scan["step_deg"]
    for frac, label in ((0.5, "half"), (1 / 3, "a third of")):
        if k == 2:
            alt = _inner_stations(stage, geometry, (step * frac,))
            name = f"inner-axis stations added at {label} the station step ({step * frac:.3g}°)"
        else:
            ang = stage.obs.angles_deg.copy()
            ang[:, k] += step * frac
            o = stage.obs
            alt = Observations(np.tile(o.fov, 2), np.concatenate([o.angles_deg, ang]), np.tile(o.t_s, 2),
                               sigma_px=np.tile(o.sigma_px, 2), t0_fov=o.t0_fov)
            name = f"{eff.settings['axis']} sweep repeated shifted by {label} its step ({step * frac:.3g}°)"
        if alt is None:
            continue
        lam = separation(alt)
        power = float(ncx2.sf(crit, 1, lam)) if np.isfinite(lam) else 1.0
        rows.append({"track": name, "noncentrality_min": lam, "power": power, "separates": power >= SEPARATION_POWER})
    lam_now = separation(stage.obs)
    return {"effect": eff.id, "axis": eff.settings["axis"], "named_period_deg": named,
            "periods_deg": periods, "statistics": [al["statistic"] for al in scan["aliases"]],
            "chi2_left": [stage.fit.chi2 + scan["statistic"] - al["statistic"] for al in scan["aliases"]],
            "band_deg": scan["band_deg"], "resolved_from_deg": scan["resolved_from_deg"],
            "alias_rule": f"on a sampling step Δ = {step:.4g}°, 1/P and 1/P ± k/Δ alias; the set lists those in the band",
            "noncentrality_now": lam_now, "separated_by": [r["track"] for r in rows if r["separates"]], "tracks": rows}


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
        if c.scan is not None and len(c.scan["aliases"]) > 1:
            params["period_deg"]["aliases"] = [a["period_deg"] for a in c.scan["aliases"]]
    else:
        var = EVIDENCE_VARIABLE.get(c.effect.id)
    evidence = (f"Δχ² = {c.delta_chi2:.1f} on {c.dof} dof, adjusted p = {np.exp(log_adj):.2g} "
                f"(log10 {log_adj / np.log(10):.1f}); χ²/dof {stage.fit.chi2_dof:.3f} → {cs.fit.chi2_dof:.3f}")
    match = [t for t in tests if t.variable == var]
    if match:
        evidence += f"; base-model residuals vs {var}: p = {match[0].p_value:.2g}"
    if c.scan is not None and len(c.scan["aliases"]) > 1:
        evidence += ("; period ambiguous: " + ", ".join(f"{a['period_deg']:.4g}°" for a in c.scan["aliases"])
                     + " fit equally well (aliases of the sampling)")
    return {"effect": c.effect.id, "settings": _jsonable(c.effect.settings), "parameters": params, "evidence": evidence,
            "delta_chi2": c.delta_chi2, "dof": c.dof, "p_adjusted": float(np.exp(log_adj)),
            "gain": {"residual_rms_px": [stage.fit.rms_px, cs.fit.rms_px], "chi2_dof": [stage.fit.chi2_dof, cs.fit.chi2_dof]}}


def _with_period_uncertainty(cs: Stage, eff: Effect) -> dict[str, float]:
    """1σ of the fitted parameters with the encoder's period (a setting found by the scan) as one more
    unknown: the phase is referred to θ = 0, far from the swept angles, so it and the period correlate."""
    J = np.column_stack([cs.fit.jac, _period_column(cs, eff)])
    norm = np.linalg.norm(J, axis=0)
    cov = np.linalg.inv((J / norm).T @ (J / norm)) / np.outer(norm, norm) * cs.fit.chi2_dof
    sig = np.sqrt(np.abs(np.diag(cov)))
    out = dict(zip(cs.free, sig[:-1].tolist()))
    out["period_deg"] = float(sig[-1])
    return out


def _jsonable(d: dict) -> dict:
    return {k: (float(v) if isinstance(v, (np.floating, float)) else v) for k, v in d.items()}
