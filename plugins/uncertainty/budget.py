"""Uncertainty budgets: linear propagation (JCGM 100) and adaptive Monte Carlo (JCGM 101 §7.9), one interface.

A sensor plugin implements :class:`BudgetProblem` for its estimator (the multi-FOV plugin's
``plugins/multifov/budget.py``, the IMU plugin's ``plugins/imu/budget.py``); everything here works on that
interface only. The linear budget takes each Type B input's sensitivity coefficients from the linearised
estimator (c = (JᵀJ)⁻¹Jᵀ ∂r/∂x of the weighted problem, times the measurand's gradient), combines them
with the fit's Type A uncertainty, finds the effective degrees of freedom by Welch–Satterthwaite
(JCGM 100 G.4.1) and the coverage factor from Student's t. The Monte Carlo draws every input from its
declared distribution (and the observations' noise at the fit's Type A level), runs the estimator on each
draw and stops by JCGM 101's adaptive rule; :func:`compare` is JCGM 101 §8's validation of the linear result.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Protocol, Sequence, runtime_checkable

import numpy as np

from .inputs import TypeBInput

COVERAGE = 0.95


@dataclass(frozen=True)
class Measurand:
    """A reported quantity: ``key`` as in the result document, its unit and estimated value."""

    key: str
    unit: str
    value: float


@runtime_checkable
class BudgetProblem(Protocol):
    """What a sensor plugin's estimator offers the budget.

    ``measurands`` the reported quantities; ``type_a()`` their Type A standard uncertainties (from the fit)
    and its degrees of freedom (one for all, or per measurand: those of the σ that scales each, e.g. per IMU triad); ``sensitivities(x)`` (m, q) the coefficients of the q independent draws of
    input x (each of standard uncertainty x.u: one for a per-run input, two for a harmonic one, one or more
    per point for a per-point one); ``draw_size(x)`` q's shape; ``trial(draws, rng)`` the measurands
    re-estimated from the observations perturbed by ``draws`` (input → array of ``draw_size``) and by
    fresh Type A noise; ``describe()`` what the budget document records of the data and the fit. Optionally
    ``default_inputs(declared)``: inputs the analysis needs and the stand does not declare, at assumed values that
    the problem notes in ``describe()`` (``metrostand budget`` appends them to the stand's).
    ``failed_checks``: what each sanity check of the calibration that ``metrostand calibrate`` fails (its SUSPECT exit
    3: the χ² band, gross outliers) found, one phrase a check, the plugin's own checks; empty when they pass.
    ``data_files``: the files a data set was read from (its descriptor and every file it references; the data set's
    SHA-256 is of their manifest, :func:`metrostand.formats.manifest_sha256`); empty for a run log.
    ``type_a_includes_per_point``: the Type A uncertainty comes from the residual scatter, which already holds
    every error that varies from point to point: per-point inputs are then listed with their contribution
    but not added (nor drawn by the Monte Carlo, whose noise is at that scatter's level).
    """

    quantities: tuple[str, ...]
    type_a_includes_per_point: bool
    failed_checks: list[str]
    data_files: list[Any]

    @property
    def measurands(self) -> list[Measurand]: ...

    def type_a(self) -> tuple[np.ndarray, float | np.ndarray]: ...

    def sensitivities(self, inp: TypeBInput) -> np.ndarray: ...

    def draw_size(self, inp: TypeBInput) -> tuple[int, ...]: ...

    def trial(self, draws: dict[TypeBInput, np.ndarray], rng: np.random.Generator) -> np.ndarray: ...

    def describe(self) -> dict[str, Any]: ...


def coverage_factor(dof: float, p: float = COVERAGE) -> float:
    """k of a two-sided coverage probability p from Student's t with ``dof`` (normal for infinite)."""
    from scipy import stats

    q = 0.5 * (1.0 + p)
    return float(stats.norm.ppf(q) if math.isinf(dof) or dof > 1e7 else stats.t.ppf(q, dof))


def welch_satterthwaite(parts: np.ndarray, dofs: np.ndarray) -> float:
    """ν_eff = u_c⁴ / Σ uᵢ⁴/νᵢ (JCGM 100 G.2b) of contributions ``parts`` (standard uncertainties) with ``dofs``."""
    uc2 = float(np.sum(parts ** 2))
    denom = float(np.sum(np.where(np.isinf(dofs), 0.0, parts ** 4 / np.where(np.isinf(dofs), 1.0, dofs))))
    return math.inf if denom == 0.0 else uc2 ** 2 / denom


def in_type_a(problem: BudgetProblem, x: TypeBInput) -> bool:
    """Whether input x is already part of the problem's Type A uncertainty (a per-point input, scatter-based Type A)."""
    return x.varies == "per_point" and bool(getattr(problem, "type_a_includes_per_point", False))


def linear_budget(problem: BudgetProblem, inputs: Sequence[TypeBInput], p: float = COVERAGE) -> list[dict[str, Any]]:
    """The JCGM 100 budget of every measurand: Type A, each Type B contribution, u_c, ν_eff, k, U.

    A contribution's ``sensitivity`` is c with |c|·u its contribution; for an input of several independent
    draws (harmonic, per point) it is the root sum of squares of their coefficients (unsigned). A contribution
    with ``in_type_a`` true is listed but already part of the Type A uncertainty (see :class:`BudgetProblem`)."""
    ua, dof = problem.type_a()
    dof_a = np.broadcast_to(np.asarray(dof, float), (len(ua),))
    coef = [problem.sensitivities(x) for x in inputs]
    out = []
    for i, m in enumerate(problem.measurands):
        rows = []
        for x, C in zip(inputs, coef):
            c = float(C[i, 0]) if C.shape[1] == 1 else float(np.sqrt(np.sum(C[i] ** 2)))
            rows.append({"input": x.id, "standard_uncertainty": x.u, "unit": x.si_unit, "sensitivity": c,
                         "sensitivity_unit": f"{m.unit}/{x.si_unit}", "contribution": abs(c) * x.u,
                         "dof": None if math.isinf(x.dof) else x.dof, "draws": int(C.shape[1]),
                         "in_type_a": in_type_a(problem, x)})
        parts = np.array([ua[i]] + [r["contribution"] for r in rows if not r["in_type_a"]])
        dofs = np.array([dof_a[i]] + [x.dof for x in inputs if not in_type_a(problem, x)], float)
        uc = float(np.sqrt(np.sum(parts ** 2)))
        nu = welch_satterthwaite(parts, dofs)
        k = coverage_factor(nu, p)
        out.append({"key": m.key, "unit": m.unit, "value": m.value,
                    "type_a": {"standard_uncertainty": float(ua[i]),
                               "dof": None if math.isinf(dof_a[i]) else float(dof_a[i])},
                    "type_b": rows, "combined_standard_uncertainty": uc,
                    "effective_dof": None if math.isinf(nu) else nu, "coverage_factor": k,
                    "expanded_uncertainty": k * uc, "coverage_probability": p})
    return out


# --------------------------------------------------------------------------------------------------
# Monte Carlo, JCGM 101 §7.9
# --------------------------------------------------------------------------------------------------
def numerical_tolerance(u: float, n_dig: int = 2) -> float:
    """δ of JCGM 101 §7.9.2: u written as c·10^l with c an ``n_dig``-digit integer, δ = ½·10^l."""
    if not u > 0:
        return 0.0
    return 0.5 * 10.0 ** (math.floor(math.log10(u)) - n_dig + 1)


def _chunk(job: tuple[BudgetProblem, Sequence[TypeBInput], int, int]) -> np.ndarray:
    problem, inputs, seed, n = job
    rng = np.random.default_rng(seed)
    out = np.empty((n, len(problem.measurands)))
    for t in range(n):
        draws = {x: x.sample(rng, problem.draw_size(x)) for x in inputs}
        out[t] = problem.trial(draws, rng)
    return out


def run_trials(problem: BudgetProblem, inputs: Sequence[TypeBInput], n: int, seed: int, workers: int | None = None,
               chunks: int = 8) -> np.ndarray:
    """(n, m) measurand values of n Monte Carlo trials (in ``chunks`` jobs over the local cores)."""
    from metrostand.parallel import map_trials

    seeds = np.random.SeedSequence(seed).generate_state(chunks)
    sizes = [n // chunks + (1 if i < n % chunks else 0) for i in range(chunks)]
    drawn = [x for x in inputs if not in_type_a(problem, x)]
    jobs = [(problem, drawn, int(s), k) for s, k in zip(seeds, sizes) if k]
    return np.concatenate(map_trials(_chunk, jobs, workers))


def _summary(Y: np.ndarray, p: float) -> np.ndarray:
    """Per measurand (4, m): mean, standard deviation, the probabilistically symmetric 100p % interval's ends."""
    lo, hi = np.quantile(Y, [0.5 * (1 - p), 0.5 * (1 + p)], axis=0)
    return np.stack([Y.mean(axis=0), Y.std(axis=0, ddof=1), lo, hi])


def adaptive_monte_carlo(problem: BudgetProblem, inputs: Sequence[TypeBInput], *, p: float = COVERAGE, n_dig: int = 2,
                         batch: int = 10_000, max_trials: int = 1_000_000, seed: int = 0,
                         workers: int | None = None) -> dict[str, Any]:
    """JCGM 101 §7.9.4: batches of ``batch`` trials (JCGM 101: max(100/(1−p), 10⁴)) until twice the standard
    deviation of the batch results of the mean, u and both interval ends is below δ (§7.9.2, ``n_dig``
    significant digits of u) for every measurand, or ``max_trials`` (then ``converged`` is False)."""
    blocks, stats = [], []
    h = 0
    converged = False
    while True:
        Y = run_trials(problem, inputs, batch, seed + h, workers)
        blocks.append(Y)
        stats.append(_summary(Y, p))
        h += 1
        if h >= 2:
            allY = np.concatenate(blocks)
            delta = np.array([numerical_tolerance(u, n_dig) for u in allY.std(axis=0, ddof=1)])
            spread = np.std(np.stack(stats), axis=0, ddof=1) / math.sqrt(h)  # (4, m)
            if np.all(2.0 * spread <= delta[None, :]):
                converged = True
                break
        if h * batch >= max_trials:
            break
    allY = np.concatenate(blocks)
    s = _summary(allY, p)
    out = {}
    for i, m in enumerate(problem.measurands):
        u = float(s[1, i])
        out[m.key] = {"mean": float(s[0, i]), "standard_uncertainty": u, "interval": [float(s[2, i]), float(s[3, i])],
                      "numerical_tolerance": numerical_tolerance(u, n_dig)}
    return {"trials": int(len(allY)), "batches": h, "batch_size": batch, "n_dig": n_dig, "converged": converged,
            "coverage_probability": p, "seed": seed, "measurands": out}


def compare(linear: list[dict[str, Any]], mc: dict[str, Any]) -> list[dict[str, Any]]:
    """JCGM 101 §8 per measurand: d_low = |y − U − y_low|, d_high = |y + U − y_high| against δ of the linear
    u_c (n_dig of the Monte Carlo), and |u_c − u_MC| against the same δ; ``agree`` when all three hold."""
    out = []
    for row in linear:
        r = mc["measurands"][row["key"]]
        delta = numerical_tolerance(row["combined_standard_uncertainty"], mc["n_dig"])
        y, U = row["value"], row["expanded_uncertainty"]
        d_low, d_high = abs(y - U - r["interval"][0]), abs(y + U - r["interval"][1])
        du = abs(row["combined_standard_uncertainty"] - r["standard_uncertainty"])
        out.append({"key": row["key"], "delta": delta, "d_low": d_low, "d_high": d_high, "u_difference": du,
                    "u_agree": du <= delta, "interval_agree": max(d_low, d_high) <= delta,
                    "agree": du <= delta and max(d_low, d_high) <= delta})
    return out
