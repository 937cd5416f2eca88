"""The IMU diagnosis: does the base model explain the data, which catalogue effects does it miss, what does
including them gain on the test samples, and which effects can this procedure not see?

The same statistics as the star sensor's (:mod:`metrostand.plugins.diagnosis.diagnose`), on the IMU's rows:

- χ² of the base fit against the per-sample white noise (descriptor, or the scatter within statics);
- candidates: every catalogue effect the rows can represent is fitted on top of the current model; its
  evidence is the likelihood ratio Δχ² on k = its free parameters, each triad's part divided by that triad's
  χ²/dof in the candidate's fit when that exceeds 1; ``outliers`` by the largest per-sample χ² (6 outputs, robustly scaled) against the
  Bonferroni bound over the samples, the samples beyond it rejected before averaging;
- forward selection with the p-values Bonferroni-adjusted over each step's candidates that were tested (not those
  not applicable, undetermined or not testable; :func:`metrostand.plugins.diagnosis.selection.forward_select`);
- gain: the RMS of the test rows' residuals (acc m/s², gyr rad/s) before and after each cause;
- observability: for every effect not named, the part of its signature at its stated magnitude that the
  current model cannot absorb gives the noncentrality of the selection test and its power; below 50 % it is
  unobservable, with the bias it hides in the base parameters and the procedure that would reveal it.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from metrostand.plugins.diagnosis.selection import Scored, forward_select
from metrostand.plugins.multifov.estimator import UndeterminedParametersError

from .calibrate import ImuFit, fit, fit_dataset
from .dataset import ImuDataset
from .effects import EFFECTS, stated
from .model import BASE_NAMES, Effect, ImuModel

FORMAT = "imu-diagnosis/1"
CHI2_6_MEDIAN = 5.348120627447122  # median of χ² with 6 dof: the robust scale of the per-sample χ²
OUTLIER_ROUNDS = 5


@dataclass
class Stage:
    """A fitted model: its effects, the fit, the samples kept (None: all)."""

    effects: list[Effect]
    fit: ImuFit
    keep: np.ndarray | None = None

    @property
    def ids(self) -> list[str]:
        return [e.id for e in self.effects] + (["outliers"] if self.keep is not None else [])


@dataclass
class Candidate:
    effect_id: str
    stage: Stage | None = None
    delta_chi2: float = 0.0
    dof: int = 0
    log_p: float = 0.0
    status: str = "fitted"
    rejected: int = 0
    largest_chi2: float = 0.0


@dataclass
class ImuProblem:
    """The data set and the base parameters this procedure does not calibrate (held at ``start``)."""

    ds: ImuDataset
    fixed: Sequence[str] = ()
    start: dict[str, float] = field(default_factory=dict)

    def fit(self, effects: list[Effect], keep: np.ndarray | None, p_from: ImuFit | None = None) -> ImuFit:
        start = dict(self.start)
        if p_from is not None:
            start.update({k: float(v) for k, v in zip(p_from.keys, p_from.p)})
        return fit_dataset(self.ds, effects, keep=keep, fixed=self.fixed, p_start=start)


def test_rms(problem: ImuProblem, stage: Stage) -> dict[str, float | None]:
    """RMS of the test rows' residuals per triad (output units), the model of ``stage``."""
    rows, y = problem.ds.rows(stage.keep)
    t = rows.test
    if not t.any():
        return {"acc": None, "gyr": None}
    r = y[t] - stage.fit.model.predict(_vector(stage.fit, rows), rows.subset(t))[0]
    use = rows.use[t]
    return {name: (float(np.sqrt(np.mean(r[use[:, k], 3 * k: 3 * k + 3] ** 2))) if use[:, k].any() else None)
            for k, name in enumerate(("acc", "gyr"))}


def _vector(res: ImuFit, rows) -> np.ndarray:
    """The fit's vector for other rows (the segment-orientation tilts exist for calibration segments only)."""
    keys = res.model.keys(rows)
    have = dict(zip(res.keys, res.p))
    return np.array([have.get(k, 0.0) for k in keys])


def _log_sf(stat: float, dof: int) -> float:
    """ln P(χ²_dof > stat); beyond where scipy's logsf underflows (−inf), the leading term of the asymptotic
    series of the upper incomplete gamma function, ln[(x/2)^(k/2−1) e^(−x/2) / Γ(k/2)] (finite, JSON-able)."""
    import math

    from scipy.stats import chi2

    if not dof:
        return 0.0
    v = float(chi2.logsf(stat, dof))
    return v if math.isfinite(v) else (dof / 2 - 1) * math.log(stat / 2) - stat / 2 - math.lgamma(dof / 2)


def score(problem: ImuProblem, stage: Stage, cand: Candidate, alpha: float) -> None:
    if cand.effect_id == "outliers":
        _score_outliers(problem, stage, cand, alpha)
        return
    eff = EFFECTS[cand.effect_id]()
    why = eff.applicable(stage.fit.rows)
    if why:
        cand.status, cand.log_p = f"not applicable: {why}", 0.0
        return
    try:
        cs = Stage(stage.effects + [eff], problem.fit(stage.effects + [eff], stage.keep, stage.fit), stage.keep)
    except UndeterminedParametersError as exc:
        cand.status, cand.log_p = f"undetermined: {', '.join(exc.names[:6])}{' …' if len(exc.names) > 6 else ''}", 0.0
        return
    cand.dof = int(cs.fit.free.sum() - stage.fit.free.sum())
    cand.delta_chi2 = stage.fit.chi2_total - cs.fit.chi2_total
    if cand.delta_chi2 < 0:  # a nested extension cannot fit worse: Δχ² is no likelihood ratio, p would be a silent 1
        cand.status = f"not testable: {_not_nested(eff)} (Δχ² = {cand.delta_chi2:.1f} < 0)"
        return
    cand.stage = cs
    cand.log_p = _log_sf(lr_statistic(stage.fit, cs.fit), cand.dof)


def _not_nested(eff: Effect) -> str:
    """Why a candidate's fit ended above the current model's."""
    if not eff.nested:
        return (f"{eff.id} is not nested with the current model (no value of its parameters switches it off), and "
                "with it the data fit worse than without it")
    return "the extended fit ended above the current model, of which it is an extension (a local minimum)"


def lr_statistic(current: ImuFit, extended: ImuFit) -> float:
    """Σ over the triads of Δχ² / max(1, χ²/dof of the extended fit): each triad's misfit scales its own
    evidence (the accelerometers' unexplained structure does not hide a gyro effect, nor inflate one)."""
    drop = np.maximum(current.chi2 - extended.chi2, 0.0)
    return float(np.sum(drop / np.maximum(1.0, extended.chi2 / np.maximum(extended.dof, 1))))


def sample_chi2(problem: ImuProblem, stage: Stage) -> tuple[np.ndarray, np.ndarray]:
    """Per-sample χ² (6 outputs, or 3 where one triad is unused) of the cal samples the screen can judge
    (statics and table rates: not hand-held turns, whose rate profile is unknown), robustly scaled; and
    their sample indices."""
    ds = problem.ds
    sr = ds.sample_rows()
    judge = (ds.role == "cal") & sr.use.any(axis=1) & ((ds.kind == "static") | (sr.on_table & (ds.kind == "rate")))
    if stage.keep is not None:
        judge &= stage.keep
    idx = np.flatnonzero(judge)
    sub = sr.subset(judge)
    pred = stage.fit.model.predict(_vector(stage.fit, sub), sub)[0]
    z = (ds.y[idx] - pred) / np.repeat(stage.fit.sigma_sample, 3)
    z = z * np.repeat(sub.use, 3, axis=1)
    d = np.sum(z**2, axis=1)
    return d / max(1.0, float(np.median(d)) / CHI2_6_MEDIAN), idx


def _score_outliers(problem: ImuProblem, stage: Stage, cand: Candidate, alpha: float) -> None:
    from scipy.stats import chi2

    d, idx = sample_chi2(problem, stage)
    n = len(d)
    if not n:
        cand.status = "not applicable: no samples to screen"
        return
    cand.largest_chi2 = float(d.max())
    cand.log_p = float(min(0.0, np.log(n) + _log_sf(float(d.max()), 6)))
    keep = np.ones(len(problem.ds), bool) if stage.keep is None else stage.keep.copy()
    current = stage
    for _ in range(OUTLIER_ROUNDS):
        dd, ii = sample_chi2(problem, current)
        bad = np.log(n) + chi2.logsf(dd, 6) < np.log(alpha)
        if not bad.any():
            break
        keep[ii[bad]] = False
        try:
            current = Stage(stage.effects, problem.fit(stage.effects, keep, current.fit), keep.copy())
        except UndeterminedParametersError as exc:  # the "outliers" are whole segments: a model term, not spikes
            cand.status, cand.log_p = f"undetermined once the flagged samples are left out: {', '.join(exc.names[:6])}", 0.0
            return
    cand.stage = current
    cand.rejected = int(len(problem.ds) - keep.sum() - (0 if stage.keep is None else len(problem.ds) - stage.keep.sum()))
    cand.delta_chi2 = stage.fit.chi2_total - current.fit.chi2_total
    cand.dof = cand.rejected


# --------------------------------------------------------------------------------------------------
# Observability of the effects not named
# --------------------------------------------------------------------------------------------------
def detectability(stage: Stage, eid: str, alpha: float, family: int) -> dict[str, Any]:
    """Power of the selection test against ``eid`` at its stated magnitude, and the bias it hides."""
    from scipy.stats import chi2, ncx2

    res = stage.fit
    rows = res.rows
    eff = EFFECTS[eid]()
    why = eff.applicable(rows)
    row: dict[str, Any] = {"effect": eid, "reveal_hint": eff.reveal, "not_applicable": bool(why)}
    if why:  # not applicable to this kind of data at all (hand-held): listed as such, not as unobservable
        row.update({"unobservable": False, "partly_unobservable": False, "power_max": 0.0, "power_min": 0.0,
                    "reason": why, "hidden_bias": None})
        return row
    model = ImuModel(list(stage.effects) + [eff])
    values = stated(eid, rows)
    p = np.concatenate([res.p, np.array([values[n] for n in eff.names(rows)])])
    if eid == "earth_rate":
        p[-1] = values["latitude_deg"]
    w = (np.sqrt(rows.n)[:, None] / np.repeat(res.sigma_sample, 3)[None, :]) * np.repeat(rows.use, 3, axis=1)
    mask = w.ravel() > 0
    J = model.predict(p, rows, jac=True)[1] * w[:, :, None]
    J = J.reshape(-1, len(p))[mask]
    JB = J[:, np.flatnonzero(res.free)]
    k = len(eff.names(rows))
    if eid == "earth_rate":  # its signature is the whole Earth rate, not a change of latitude
        sig = ((model.predict(p, rows)[0] - ImuModel(list(stage.effects)).predict(res.p, rows)[0]) * w).ravel()[mask][:, None]
    else:
        sig = J[:, -k:] * p[-k:]  # each parameter's column at its stated size
    Q, _ = np.linalg.qr(JB)
    W = sig - Q @ (Q.T @ sig)
    s = np.linalg.svd(W, compute_uv=False)
    kk = W.shape[1]
    crit = chi2.isf(alpha / max(family, 1), kk)
    total = sig.sum(axis=1)
    lam_total = float(np.sum((total - Q @ (Q.T @ total)) ** 2))  # the effect at its stated values, all at once
    lam_max = max(float(s.max() ** 2), lam_total)
    power = lambda lam: float(ncx2.sf(crit, kk, max(lam, 1e-12)))  # noqa: E731
    dp, *_ = np.linalg.lstsq(JB, total, rcond=None)
    sig_b = res.sigma[np.flatnonzero(res.free)]
    keys = [res.keys[i] for i in np.flatnonzero(res.free)]
    order = np.argsort(-np.abs(dp / np.where(sig_b > 0, sig_b, 1)))[:4]
    row.update({"dof": kk, "noncentrality_max": lam_max, "noncentrality_min": float(s.min() ** 2),
                "power_max": power(lam_max), "power_min": power(float(s.min() ** 2)),
                "visible_fraction": float(np.linalg.norm(W) / max(np.linalg.norm(sig), 1e-300)),
                "stated": values})
    row["unobservable"] = row["power_max"] < 0.5
    row["partly_unobservable"] = row["power_min"] < 0.5 <= row["power_max"]
    row["hidden_bias"] = {"largest": [{"parameter": keys[i], "bias": float(dp[i]), "sigma": float(sig_b[i]),
                                       "bias_over_sigma": float(dp[i] / sig_b[i]) if sig_b[i] else None} for i in order],
                          "unexplained_rms_weighted": float(np.sqrt(np.mean((total - JB @ dp) ** 2)))}
    return row


# --------------------------------------------------------------------------------------------------
# The diagnosis
# --------------------------------------------------------------------------------------------------
def diagnose(problem: ImuProblem, *, alpha: float = 0.01, max_effects: int = 4,
             effects: Sequence[str] | None = None) -> dict[str, Any]:
    from scipy.stats import chi2 as chi2_dist

    t0 = time.perf_counter()
    ids = sorted(EFFECTS) + ["outliers"]
    if effects is not None:
        ids = [e for e in ids if e in effects]
    base = Stage([], problem.fit([], None))
    chi2_test = {"chi2": base.fit.chi2_total, "dof": base.fit.dof_total, "chi2_dof": base.fit.chi2_dof,
                 "p_value": float(chi2_dist.sf(base.fit.chi2_total, base.fit.dof_total)),
                 "per_triad": {t: {"chi2": float(base.fit.chi2[i]), "dof": int(base.fit.dof[i])}
                               for i, t in enumerate(("acc", "gyr"))},
                 "sigma": base.fit.sigma_sample.tolist(),
                 "sigma_source": "descriptor" if base.fit.known_sigma else "static_scatter"}
    chi2_test["consistent"] = chi2_test["p_value"] > alpha

    def fitted(stage: Stage) -> list[Candidate]:
        cands = [Candidate(e) for e in ids if e not in stage.ids]
        for c in cands:
            score(problem, stage, c, alpha)
        return cands

    sel = forward_select(base, fitted, lambda stage, c: c.stage, alpha=alpha, max_steps=max_effects, tested=_tested)
    final: Stage = sel.model
    gains = {id(s.current): test_rms(problem, s.current) for s in sel.chosen}
    causes = [_cause(problem, s, gains[id(s.current)]) for s in sel.chosen]
    named = set(final.ids)
    last = {r.candidate.effect_id: r.candidate.status for r in sel.table}
    obs_rows = []
    for e in sorted(EFFECTS):
        if e in named:
            continue
        row = detectability(final, e, alpha, sel.family)
        if last.get(e, "").startswith("undetermined"):  # visible as misfit, perhaps, but it cannot be fitted apart
            row.update({"unobservable": True, "reason": f"{last[e]} (more parameters than these segments determine)"})
        obs_rows.append(row)
    return {
        "format": FORMAT,
        "name": problem.ds.name,
        "source": str(problem.ds.path) if problem.ds.path else problem.ds.name,
        "fixed": list(problem.fixed),
        "chi2_test": chi2_test,
        "baseline": _summary(problem, base),
        "extended": _summary(problem, final),
        "causes": causes,
        "candidates": [_candidate_row(s) for s in sel.table],
        "selection": {"alpha": alpha, "test": "likelihood ratio (Σ per triad Δχ² / max(1, χ²/dof)), Bonferroni over the candidates tested in each step",
                      "family_size_last_step": sel.family},
        "observability": obs_rows,
        "unobservable": sorted(r["effect"] for r in obs_rows if r["unobservable"]),
        "not_applicable": sorted(r["effect"] for r in obs_rows if r["not_applicable"]),
        "solver": {"seconds": time.perf_counter() - t0},
    }


def summary_line(doc: dict[str, Any]) -> str:
    """The diagnosis in one line: causes, effects this procedure cannot see, effects this kind of data cannot show."""
    def names(key: str) -> str:
        return ", ".join(doc.get(key) or []) or "none"

    causes = ", ".join(c["effect"] for c in doc.get("causes", [])) or "none"
    return f"causes: {causes}; unobservable: {names('unobservable')}; not applicable: {names('not_applicable')}"


def _summary(problem: ImuProblem, stage: Stage) -> dict[str, Any]:
    return {"effects": stage.ids, "chi2": stage.fit.chi2_total, "dof": stage.fit.dof_total,
            "chi2_dof": stage.fit.chi2_dof, "test_rms": test_rms(problem, stage)}


def _tested(c: Candidate) -> bool:
    """Whether the candidate was tested: the others (not applicable, undetermined, not testable) have no p, not
    p = 1, and are not in the Bonferroni family of their step."""
    return c.status == "fitted"


def _candidate_row(s: Scored[Stage, Candidate]) -> dict[str, Any]:
    c = s.candidate
    tested = _tested(c)
    return {"step": s.step, "effect": c.effect_id, "status": c.status, "dof": c.dof, "delta_chi2": c.delta_chi2,
            "nested": EFFECTS[c.effect_id].nested if c.effect_id in EFFECTS else True,
            "log10_p": c.log_p / np.log(10) if tested else None,
            "p_adjusted": float(np.exp(s.log_p_adjusted)) if tested else None, "verdict": s.verdict}


def _cause(problem: ImuProblem, s: Scored[Stage, Candidate], before: dict[str, float | None]) -> dict[str, Any]:
    c, stage = s.candidate, s.current
    cs = c.stage
    after = test_rms(problem, cs)
    gain = {"test_rms_acc": [before["acc"], after["acc"]], "test_rms_gyr": [before["gyr"], after["gyr"]],
            "chi2_dof": [stage.fit.chi2_dof, cs.fit.chi2_dof]}
    if c.effect_id == "outliers":
        return {"effect": "outliers", "parameters": {"n_rejected": {"value": c.rejected, "sigma": None}},
                "evidence": (f"largest sample χ² {c.largest_chi2:.1f} (6 dof, robustly scaled) beyond the Bonferroni "
                             f"bound over the samples; rejected {c.rejected} sample(s)"),
                "p_adjusted": float(np.exp(s.log_p_adjusted)), "delta_chi2": c.delta_chi2, "gain": gain}
    eff = cs.effects[-1]
    params = {}
    for name in eff.names(cs.fit.rows):
        i = cs.fit.keys.index(f"{eff.id}.{name}")
        params[name] = {"value": float(cs.fit.p[i]), "sigma": float(cs.fit.sigma[i]), "unit": eff.unit(name)}
    evidence = (f"Δχ² = {c.delta_chi2:.1f} on {c.dof} dof, adjusted p = {np.exp(s.log_p_adjusted):.2g} "
                f"(log10 {s.log_p_adjusted / np.log(10):.1f}); χ²/dof {stage.fit.chi2_dof:.3f} → {cs.fit.chi2_dof:.3f}")
    return {"effect": eff.id, "parameters": params, "evidence": evidence, "delta_chi2": c.delta_chi2, "dof": c.dof,
            "p_adjusted": float(np.exp(s.log_p_adjusted)), "gain": gain}


__all__ = ["ImuProblem", "diagnose", "BASE_NAMES", "fit"]
