"""The paper's estimator (section 2.2): Levenberg–Marquardt stages with analytic Jacobians and uncertainties.

:func:`fit` runs one stage on the calibration points of an :class:`Observations` (test points are kept
out); :func:`calibrate` runs the paper's two stages (pinhole, then full model plus any catalogue
effects) and returns a :class:`~.calibration.CalibrationResult`.

Residuals are weighted by ``obs.sigma_px`` when given (then χ² is in units of the stated noise).
The linear-loss solver is a Levenberg–Marquardt on the normal equations assembled FOV block by FOV
block (each FOV's rows depend only on the star and that FOV's parameters), with Marquardt's diagonal
scaling; robust losses go to ``scipy.optimize.least_squares`` (``trf``) with the same Jacobian.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from functools import cached_property, partial
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Iterable, Protocol, Sequence, runtime_checkable

import numpy as np
from scipy.linalg import lapack

from metrostand.errors import UserError

from .calibration import CalibrationResult
from .model import DISTORTION_NAMES, PINHOLE_FOV_NAMES, Effect, Geometry, MultiFovModel, Observations

if TYPE_CHECKING:
    from .dataset import Dataset

RANK_TOL = 1e-6  # smallest singular value of the column-normalised Jacobian, relative to the largest, that
# still determines its direction: below it (JᵀJ condition > 1e12) the covariance has no correct digits
STAGE1_STEP_SIGMA_TOL = 1e-2  # stage 1 only starts stage 2: converged when no step exceeds 1 % of its σ
LAMBDA0 = 1e-8  # initial damping relative to diag(JᵀJ): nearly Gauss–Newton; raised on a failed step
ACCEL_GAIN = 1e-2  # a step predicted to lower the cost by more than this share gets the geodesic acceleration
ACCEL_H = 0.1  # its finite-difference step, as a fraction of the step (Transtrum & Sethna 2012)
ACCEL_MAX = 0.75  # the correction is dropped when |acceleration| exceeds this share of |step| (scaled norms)


Block = tuple[int, "np.ndarray | slice", np.ndarray, np.ndarray, "np.ndarray | None"]


@runtime_checkable
class EstimatorLayout(Protocol):
    """The parameter vector as the estimator sees it: global parameters first, then per group.

    ``keys`` names every parameter, ``index`` maps a key to its position, ``n_global`` counts the
    parameters every group depends on; ``local_columns(group)`` gives the positions of a group's local
    vector (the globals, then its own), ``scales()`` each parameter's typical size (convergence test).
    """

    @property
    def keys(self) -> list[str]: ...

    @property
    def index(self) -> dict[str, int]: ...

    @property
    def n_global(self) -> int: ...

    @property
    def size(self) -> int: ...

    def local_columns(self, group: int) -> np.ndarray: ...

    def scales(self) -> np.ndarray: ...


@runtime_checkable
class EstimatorGroups(Protocol):
    """The groups of rows (FOVs for the turntable model, sky frames for compare's sky model)."""

    @property
    def fov_ids(self) -> tuple[int, ...]: ...


@runtime_checkable
class EstimatorModel(Protocol):
    """What :func:`fit` needs of a model: implemented by :class:`~.model.MultiFovModel` and by
    :class:`metrostand.plugins.compare.sky_model.SkyStructureModel`.

    ``blocks(p, obs, jac)`` gives per group ``(group id, rows of obs, global columns of its local
    vector, predicted centroids (n_g, 2) px, local Jacobian (L, 2, n_g) or None)``, the rows of a group
    depending only on the globals and the group's own parameters (the estimator does not write to
    the Jacobian); ``predict(p, obs)`` the centroids (n, 2) px of all rows.
    """

    @property
    def layout(self) -> EstimatorLayout: ...

    @property
    def geometry(self) -> EstimatorGroups: ...

    def blocks(self, p: np.ndarray, obs: Observations, jac: bool = False) -> list[Block]: ...

    def predict(self, p: np.ndarray, obs: Observations, jac: bool = False) -> tuple[np.ndarray, np.ndarray | None]: ...


class UndeterminedParametersError(UserError, ValueError):
    """The data cannot determine some free parameters; ``names`` lists them, ``short`` the FOVs with too few
    calibration points for their own parameters: {FOV id: (points, points needed)}."""

    def __init__(self, names: Sequence[str], message: str, short: dict[int, tuple[int, int]] | None = None):
        self.names = list(names)
        self.short = dict(short or {})
        super().__init__(message)

    def of(self, source: str | Path,
           todo: str = "widen the grid or add points, or hold these parameters with --fixed") -> UndeterminedParametersError:
        """This error naming the data set or run log ``source`` the points came from, with what to do about it
        (``todo`` when no FOV is short of points: another sensor type's data says it in its own terms)."""
        self.file = source
        log = Path(source).suffix.lower() == ".mcap"
        if not self.short:
            self.hint = todo
            return self
        held = "; ".join(f"{n} calibration point{'s' * (n != 1)} of FOV {fid} ({need} needed)"
                         for fid, (n, need) in self.short.items())
        todo = ("recover or resume it if the run was cut short (metrostand recover / run … --resume), else re-run with "
                "more points of that FOV") if log else "add points of that FOV, or hold its parameters with --fixed"
        self.hint = f"the {'run log' if log else 'data set'} holds {held}: {todo}"
        return self


def check_fixed(fixed: Iterable[str], keys: Sequence[str]) -> None:
    """Refuse a parameter to hold fixed (``--fixed``, an analysis' ``fixed``) that the model does not have (``keys``),
    naming the known ones: a misspelt or out-of-range name must not be ignored."""
    known = set(keys)
    unknown = [k for k in dict.fromkeys(fixed) if k not in known]
    if unknown:
        raise UserError(f"--fixed {unknown[0]}: the model has no such parameter (known: {', '.join(keys)})",
                        hint="give --fixed (or the analysis' fixed) one of those names")


@dataclass
class FitResult:
    """One LM stage. ``p`` full vector; ``cov`` (k, k) over the free parameters (σ² from residuals, n − k,
    unless the known σ was used); ``sigma`` / ``crb_sigma`` full length (0 for fixed parameters;
    ``crb_sigma`` None when the centroid noise is unknown); ``residuals_px`` (n, 2) measured − predicted
    on the fitted points; ``nfev`` model evaluations, ``njev`` of them with the Jacobian; ``jac`` (2n, k)
    the final weighted Jacobian of the free parameters (rows u, v per point)."""

    p: np.ndarray
    keys: list[str]
    free: np.ndarray
    cov: np.ndarray
    sigma: np.ndarray
    crb_sigma: np.ndarray | None
    crb_cov: np.ndarray | None
    residuals_px: np.ndarray
    rms_px: float
    chi2: float
    dof: int
    chi2_dof: float
    iterations: int
    nfev: int
    njev: int
    seconds: float
    jac_fn: Callable[[], np.ndarray] = field(repr=False)
    converged: bool = True
    message: str = ""

    @cached_property
    def jac(self) -> np.ndarray:
        """(2n, k) the final weighted Jacobian of the free parameters, made on first use."""
        return self.jac_fn()

    @property
    def free_keys(self) -> list[str]:
        return [k for k, f in zip(self.keys, self.free) if f]

    def correlation(self) -> np.ndarray:
        s = np.sqrt(np.diag(self.cov))
        with np.errstate(invalid="ignore", divide="ignore"):
            return self.cov / np.outer(s, s)

    def value(self, key: str) -> float:
        return float(self.p[self.keys.index(key)])


def free_mask(model: EstimatorModel, free: np.ndarray | Iterable[str]) -> np.ndarray:
    """A bool mask over ``model.layout.keys`` from a mask or a list of keys (unknown keys are an error)."""
    if isinstance(free, np.ndarray) and free.dtype == bool:
        if free.shape != (model.layout.size,):
            raise ValueError(f"free mask has shape {free.shape}, the model has {model.layout.size} parameters")
        return free.copy()
    mask = np.zeros(model.layout.size, bool)
    for k in free:
        if k not in model.layout.index:
            raise KeyError(f"unknown parameter {k!r} (parameters: {', '.join(model.layout.keys)})")
        mask[model.layout.index[k]] = True
    return mask


class _Problem:
    """Weighted residuals and the block-assembled normal equations of one stage."""

    def __init__(self, model: EstimatorModel, obs: Observations, free: np.ndarray):
        self.model, self.obs, self.free = model, obs, free
        self.w = 1.0 / obs.sigma_px if obs.sigma_px is not None else np.ones(len(obs))
        # one weight for every point (the usual case: the same σ and frame count everywhere): the normal
        # equations then take the model's Jacobian as it is, scaled once, instead of a weighted copy
        self.w0 = float(self.w[0]) if len(self.w) and np.all(self.w == self.w[0]) else None
        self.fidx = np.flatnonzero(free)
        pos = np.full(len(free), -1)
        pos[self.fidx] = np.arange(len(self.fidx))
        self.pos = pos
        self.k = len(self.fidx)
        self.nfev = 0  # model evaluations (residuals only, or with the Jacobian)
        self.njev = 0  # of them with the Jacobian
        self._placements: dict[int, tuple] = {}

    def residuals(self, p: np.ndarray) -> np.ndarray:
        """Weighted residuals (n, 2), measured − predicted."""
        self.nfev += 1
        uv, _ = self.model.predict(p, self.obs)
        return (self.obs.uv_px - uv) * self.w[:, None]

    def normal(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, list]:
        """Weighted residuals r (n, 2), JᵀJ (k, k), Jᵀr (k,) of the free parameters, and the blocks
        ``(rows, free positions, local Jacobian (k_f, 2, n_f), its weight)``: the weighted Jacobian is the
        local one times the weight, a scalar (:attr:`w0`) or per point (then the local one is weighted already
        and the weight is 1).

        J is the Jacobian of the *predicted* centroids (so the Gauss–Newton step is +A⁻¹Jᵀr).
        """
        self.nfev += 1
        self.njev += 1
        A = np.zeros((self.k, self.k))
        g = np.zeros(self.k)
        r = np.empty((len(self.obs), 2))
        blocks = []
        for fid, rows, cols, value, d in self.model.blocks(p, self.obs, True):
            w = self.w[rows]
            rr = (self.obs.uv_px[rows] - value) * w[:, None]
            r[rows] = rr
            sel, gi, ix = self._placement(fid, cols)
            d = d if sel is None else d[sel]
            d, scale = (d * w, 1.0) if self.w0 is None else (d, self.w0)
            du, dv = d[:, 0], d[:, 1]  # u and v rows as laid out (row-strided views of the model's array)
            A[ix] += scale * scale * (du @ du.T + dv @ dv.T)
            g[gi] += scale * (du @ rr[:, 0] + dv @ rr[:, 1])
            blocks.append((rows, gi, d, scale))
        return r, A, g, blocks

    def _placement(self, fid: int, cols: np.ndarray) -> tuple[np.ndarray | None, np.ndarray, tuple]:
        """For a block's global columns: the free ones among them (None: all), their positions, and the
        index of their sub-matrix of A (cached: they do not change within a stage)."""
        if fid not in self._placements:
            sel = self.pos[cols] >= 0
            gi = self.pos[cols][sel]
            self._placements[fid] = (None if sel.all() else sel, gi, np.ix_(gi, gi))
        return self._placements[fid]

    def jtv(self, blocks: list, y: np.ndarray) -> np.ndarray:
        """Jᵀ·y (k,) of the weighted Jacobian in ``blocks`` with rows ``y`` (n, 2)."""
        out = np.zeros(self.k)
        for rows, gi, d, scale in blocks:
            out[gi] += scale * (d[:, 0] @ y[rows, 0] + d[:, 1] @ y[rows, 1])
        return out

    def dense_jac(self, blocks: list) -> np.ndarray:
        """(2n, k) Jacobian, rows (u, v) per point in observation order."""
        n = len(self.obs)
        J = np.zeros((n, 2, self.k))
        for rows, gi, d, scale in blocks:
            block = scale * d.transpose(2, 1, 0)
            if isinstance(rows, slice):
                J[rows][:, :, gi] = block
            else:
                J[np.ix_(np.arange(n)[rows], [0, 1], gi)] = block
        return J.reshape(2 * n, self.k)


def _check_rank(A: np.ndarray, keys: list[str], where: str) -> np.ndarray:
    """(JᵀJ)⁻¹ from the normal matrix A, through the eigenvalues of its column-normalised form.

    Raises :class:`UndeterminedParametersError` naming the free parameters of the (numerically) null
    directions: relative singular values of the column-normalised Jacobian below ``RANK_TOL``. The
    inverse is then positive definite, so every σ is finite.
    """
    d = np.sqrt(np.diag(A))
    zero = d <= 0
    if zero.any():
        names = [keys[i] for i in np.flatnonzero(zero)]
        raise UndeterminedParametersError(names, f"the data cannot determine {', '.join(names)} "
                                          f"(no sensitivity to them at {where})")
    An = A / np.outer(d, d)
    ev = np.linalg.eigvalsh(An)
    if np.sqrt(max(ev[0], 0.0) / ev[-1]) >= RANK_TOL:
        inv = _inv_spd(An)
        if inv is not None:
            return inv / np.outer(d, d)
    ev, V = np.linalg.eigh(An)  # the null directions, or an inverse that Cholesky could not give
    ratio = np.sqrt(np.clip(ev, 0.0, None) / ev[-1])
    small = ratio < RANK_TOL
    if small.any():
        weight = np.sum(V[:, small] ** 2, axis=1)
        names = [keys[i] for i in np.flatnonzero(weight > 0.05)]
        raise UndeterminedParametersError(names, f"the data cannot determine {', '.join(names)} "
                                          f"(rank-deficient Jacobian at {where}: relative singular value "
                                          f"{ratio[0]:.1e} < {RANK_TOL:g}; these parameters move together "
                                          "without changing the prediction)")
    return (V / ev) @ V.T / np.outer(d, d)


def _inv_spd(M: np.ndarray) -> np.ndarray | None:
    """The inverse of a symmetric positive-definite matrix by its Cholesky factor (LAPACK potrf/potri);
    None when the factorisation fails (not numerically positive definite)."""
    c, info = lapack.dpotrf(M, lower=False)
    if info:
        return None
    inv, info = lapack.dpotri(c, lower=False)
    if info:
        return None
    return np.triu(inv) + np.triu(inv, 1).T


def _check_counts(model: EstimatorModel, obs: Observations, free: np.ndarray) -> None:
    """Too few points: per FOV (its own free parameters) and overall."""
    keys = model.layout.keys
    ng = model.layout.n_global
    counts = {fid: int(np.sum(obs.fov == fid)) for fid in model.geometry.fov_ids}
    under, short = [], {}
    for fid, n in counts.items():
        cols = model.layout.local_columns(fid)[ng:]
        own = [keys[c] for c in cols if free[c]]
        if own and 2 * n < len(own):
            under += own
            short[fid] = (n, -(-len(own) // 2))  # a point gives two residuals (u, v)
    if under:
        empty = [str(f) for f, n in counts.items() if n == 0]
        why = f"no points in FOV {', '.join(empty)}; " if empty else ""
        raise UndeterminedParametersError(under, f"too few points to determine {', '.join(under)} "
                                          f"({why}points per FOV: {counts})", short)
    k = int(free.sum())
    if 2 * len(obs) <= k:
        names = [keys[i] for i in np.flatnonzero(free)]
        raise UndeterminedParametersError(names, f"too few points: {len(obs)} points give {2 * len(obs)} "
                                          f"residuals for {k} free parameters")


def fit(model: EstimatorModel, obs: Observations, p0: np.ndarray, free: np.ndarray | Iterable[str], *,
        loss: str = "linear", f_scale: float | None = None, max_iter: int = 100, use_known_sigma: bool = False,
        xtol: float = 1e-10, step_sigma_tol: float = 1e-3) -> FitResult:
    """One LM stage of any :class:`EstimatorModel` on the calibration points of ``obs`` from ``p0`` with the
    parameters ``free``.

    Raises :class:`UndeterminedParametersError` for rank deficiency (SVD of the column-normalised
    Jacobian at the start and at the solution) and for too few points. Runs with one BLAS thread
    (:func:`one_blas_thread`).
    """
    with one_blas_thread():
        return _fit(model, obs, p0, free, loss=loss, f_scale=f_scale, max_iter=max_iter, use_known_sigma=use_known_sigma,
                    xtol=xtol, step_sigma_tol=step_sigma_tol)


_BLAS_CONTROLLER: Any = None


def one_blas_thread() -> Any:
    """A context with BLAS limited to one thread. The estimator's products are small (k ≤ a few dozen
    columns): OpenBLAS's threads, woken for each, only add wake-up time (a 3-FOV solve: 11.6 ms with two
    threads, 10.3 ms with one, on a quiet machine; docs/calibration.md). The threadpoolctl controller is
    made once per process (the context then costs ≈ 10 µs)."""
    global _BLAS_CONTROLLER
    if _BLAS_CONTROLLER is None:
        from threadpoolctl import ThreadpoolController

        _BLAS_CONTROLLER = ThreadpoolController()
    return _BLAS_CONTROLLER.limit(limits=1, user_api="blas")


def _fit(model: EstimatorModel, obs: Observations, p0: np.ndarray, free: np.ndarray | Iterable[str], *, loss: str,
         f_scale: float | None, max_iter: int, use_known_sigma: bool, xtol: float, step_sigma_tol: float) -> FitResult:
    t0 = time.perf_counter()
    mask = free_mask(model, free)
    cal = obs.calibration_points()
    if cal.uv_px is None:
        raise ValueError("observations without centroids cannot be fitted")
    _check_counts(model, cal, mask)
    prob = _Problem(model, cal, mask)
    free_keys = [model.layout.keys[i] for i in prob.fidx]
    p = np.array(p0, float)
    r, A, g, blocks = prob.normal(p)
    _check_rank(A, free_keys, "the start values")
    if loss == "linear":
        p, r, A, g, blocks, it, converged, msg = _lm(prob, p, r, A, g, blocks, max_iter, xtol, step_sigma_tol)
    else:
        p, it, converged, msg = _scipy_robust(prob, p, loss, f_scale, max_iter)
        r, A, g, blocks = prob.normal(p)
    cov_unit = _check_rank(A, free_keys, "the solution")
    n, k = 2 * len(cal), prob.k
    dof = n - k
    chi2 = float(np.sum(r * r))
    known = cal.sigma_px is not None
    s2 = 1.0 if (use_known_sigma and known) else chi2 / dof
    cov = cov_unit * s2
    sigma = np.zeros(model.layout.size)
    sigma[prob.fidx] = np.sqrt(np.diag(cov))
    crb_sigma = crb_cov = None
    if known:
        crb_cov = cov_unit
        crb_sigma = np.zeros(model.layout.size)
        crb_sigma[prob.fidx] = np.sqrt(np.diag(cov_unit))
    res_px = r / prob.w[:, None]
    return FitResult(p=p, keys=list(model.layout.keys), free=mask, cov=cov, sigma=sigma, crb_sigma=crb_sigma,
                     crb_cov=crb_cov, residuals_px=res_px, rms_px=float(np.sqrt(np.mean(res_px ** 2))),
                     chi2=chi2, dof=dof, chi2_dof=chi2 / dof, iterations=it, nfev=prob.nfev, njev=prob.njev,
                     seconds=time.perf_counter() - t0, jac_fn=partial(prob.dense_jac, blocks), converged=converged, message=msg)


def _lm(prob: _Problem, p: np.ndarray, r: np.ndarray, A: np.ndarray, g: np.ndarray, blocks: list,
        max_iter: int, xtol: float, step_sigma_tol: float) -> tuple:
    """Levenberg–Marquardt (Nielsen's damping update) with Marquardt scaling by diag(JᵀJ).

    Starts nearly Gauss–Newton (``LAMBDA0``). Converged when a step moves no parameter by more than
    ``step_sigma_tol`` of its current statistical σ or ``xtol`` of its typical scale (ParamSpec.scale),
    or when a step that failed to lower the cost was already that small (the cost's rounding floor).
    """
    scale = prob.model.layout.scales()[prob.fidx]
    dof = max(2 * len(prob.obs) - prob.k, 1)
    cost = 0.5 * float(np.sum(r * r))
    lam, nu = LAMBDA0, 2.0
    eye = np.eye(prob.k)
    for it in range(1, max_iter + 1):
        dmax = np.sqrt(np.diag(A))
        As = A / np.outer(dmax, dmax)
        step = _solve_spd(As + lam * eye, g / dmax) / dmax
        sig = np.sqrt(_diag_inv_spd(As) * (2.0 * cost / dof)) / dmax
        tiny = bool(np.all(np.abs(step) <= np.maximum(step_sigma_tol * sig, xtol * scale)))
        if tiny and lam <= LAMBDA0:
            # an undamped step this small changes nothing that matters: p is the solution, and r, A, g
            # (hence σ and the covariance) belong exactly to it
            return p, r, A, g, blocks, it, True, "converged"
        predicted = 0.5 * float(step @ (lam * (dmax ** 2) * step + g))
        total = step
        if not tiny and predicted > ACCEL_GAIN * cost:
            total = step + _acceleration(prob, p, r, A, blocks, step, As + lam * eye, dmax)
        p_new = p.copy()
        p_new[prob.fidx] += total
        r_new, A_new, g_new, blocks_new = prob.normal(p_new)
        cost_new = 0.5 * float(np.sum(r_new * r_new))
        rho = (cost - cost_new) / predicted if predicted > 0 else -1.0
        if rho > 0:
            p, r, A, g, blocks, cost = p_new, r_new, A_new, g_new, blocks_new, cost_new
            lam *= max(0.1, 1.0 - (2.0 * rho - 1.0) ** 3)
            nu = 2.0
            if tiny:
                return p, r, A, g, blocks, it, True, "converged"
        else:
            if tiny or cost == 0.0 or np.all(np.abs(step) <= 1e3 * xtol * scale):
                return p, r, A, g, blocks, it, True, "converged (at the cost's rounding floor)"
            if lam <= 10.0 * LAMBDA0:
                # Watchdog: a Gauss–Newton step that overshoots along a curved valley (stage 2 leaving the
                # pinhole optimum) usually lands in the basin of the minimum; look one step further
                # before damping, and keep both steps if that one is below the current cost.
                d2 = np.sqrt(np.diag(A_new))
                step2 = _solve_spd(A_new / np.outer(d2, d2) + lam * eye, g_new / d2) / d2
                p_two = p_new.copy()
                p_two[prob.fidx] += step2
                r2, A2, g2, blocks2 = prob.normal(p_two)
                cost2 = 0.5 * float(np.sum(r2 * r2))
                if cost2 < cost:
                    p, r, A, g, blocks, cost = p_two, r2, A2, g2, blocks2, cost2
                    continue
            lam = max(lam * nu, 1e-6)
            nu *= 2.0
    return p, r, A, g, blocks, max_iter, False, f"not converged in {max_iter} iterations"


def _diag_inv_spd(M: np.ndarray) -> np.ndarray:
    """diag(M⁻¹) of a symmetric positive-definite M = RᵀR: the row sums of squares of R⁻¹ (LAPACK potrf,
    trtri); from the pseudo-inverse if M is not numerically positive definite."""
    c, info = lapack.dpotrf(M, lower=False)
    if info == 0:
        r_inv, info = lapack.dtrtri(c, lower=False)
        if info == 0:
            return np.einsum("ij,ij->i", r_inv, r_inv)
    return np.abs(np.diag(np.linalg.pinv(M)))


def _solve_spd(M: np.ndarray, b: np.ndarray) -> np.ndarray:
    """M⁻¹b for the damped, scaled normal matrix: Cholesky (LAPACK posv), least squares if M is not
    numerically positive definite."""
    _, x, info = lapack.dposv(M, b, lower=False)
    return x if info == 0 else np.linalg.lstsq(M, b, rcond=None)[0]


def _acceleration(prob: _Problem, p: np.ndarray, r: np.ndarray, A: np.ndarray, blocks: list, step: np.ndarray,
                  M: np.ndarray, dmax: np.ndarray) -> np.ndarray:
    """The geodesic-acceleration correction ½·a to the LM ``step`` (Transtrum & Sethna 2012).

    a solves the damped normal equations (scaled matrix ``M``, scales ``dmax``) for the second directional
    derivative of the prediction along the step, taken by a finite difference over ``ACCEL_H`` of the step:
    Jᵀ·y'' = (2/h)·(Jᵀ(r − r_h)/h − JᵀJ·step), with r_h the weighted residuals at p + h·step (one
    evaluation without Jacobian). Zero when |a| > ``ACCEL_MAX``·|step| (scaled norms), where the
    second-order model does not hold.
    """
    q = p.copy()
    q[prob.fidx] += ACCEL_H * step
    r_h = prob.residuals(q)  # measured − predicted: the prediction moved by r − r_h
    jt_second = (2.0 / ACCEL_H) * (prob.jtv(blocks, r - r_h) / ACCEL_H - A @ step)
    a = -_solve_spd(M, jt_second / dmax) / dmax
    if np.linalg.norm(a * dmax) > ACCEL_MAX * np.linalg.norm(step * dmax):
        return np.zeros_like(step)
    return 0.5 * a


def _scipy_robust(prob: _Problem, p: np.ndarray, loss: str, f_scale: float | None, max_iter: int) -> tuple:
    """A robust-loss stage through scipy.optimize.least_squares (trf) with the analytic Jacobian."""
    from scipy.optimize import least_squares

    base = p.copy()

    def full(x: np.ndarray) -> np.ndarray:
        q = base.copy()
        q[prob.fidx] = x
        return q

    def fun(x: np.ndarray) -> np.ndarray:
        return -prob.residuals(full(x)).reshape(-1)

    def jac(x: np.ndarray) -> np.ndarray:
        _, _, _, blocks = prob.normal(full(x))
        return prob.dense_jac(blocks)

    res = least_squares(fun, p[prob.fidx], jac=jac, method="trf", loss=loss, f_scale=f_scale or 1.0,
                        x_scale="jac", max_nfev=max_iter * 10)
    return full(res.x), int(res.nfev), bool(res.success), str(res.message)


# --------------------------------------------------------------------------------------------------
# The two stages
# --------------------------------------------------------------------------------------------------
def stage_keys(model: MultiFovModel, names: Iterable[str]) -> list[str]:
    """The star keys plus ``names`` for every FOV."""
    return ["star_xi", "star_eta"] + [model.layout.key(nm, fid) for fid in model.geometry.fov_ids for nm in names]


def calibrate(data: Dataset | tuple, effects: Sequence[Effect] = (), *, extra_free: Iterable[str] = (),
              fixed: Iterable[str] = (), nominal: dict[int, dict[str, float]] | None = None,
              loss: str = "linear", f_scale: float | None = None, max_iter: int = 100,
              use_known_sigma: bool = False) -> CalibrationResult:
    """The paper's two stages on a :class:`Dataset` or an ``(obs, geometry[, nominal])`` tuple.

    Stage 1: star direction, yaw/pitch/roll, f, x0, y0 of every FOV, from the nominal values (``nominal``
    per FOV in model units, rad/mm/px; a data set brings its own). Stage 2: adds q1, q2, p1, p2 and every
    parameter of ``effects`` (catalogue :class:`Effect` instances), started from stage 1, plus
    ``extra_free`` keys, minus ``fixed`` keys. Robust ``loss`` applies to stage 2.
    """
    meta: dict[str, Any] = {}
    truth = sensor = None
    if isinstance(data, tuple):
        obs, geometry = data[0], data[1]
        if len(data) > 2 and nominal is None:
            nominal = data[2]
    else:
        obs, geometry = data.points(), data.geometry()
        nominal = nominal or data.nominal_values()
        meta = data.summary()
        sensor = {"name": data.name, "serial": str(data.extra.get("serial") or "")}
        if "simulation" in data.extra:
            from .simulate import dataset_truth

            truth = dataset_truth(data)
    nominal = {fid: v for fid, v in (nominal or {}).items() if fid in geometry.fov_ids}
    m1 = MultiFovModel(geometry)
    p0 = m1.vector(fovs=nominal)
    m2 = MultiFovModel(geometry, effects) if effects else m1  # one model: stage 2 starts at stage 1's last evaluation
    check_fixed(fixed, m2.layout.keys)
    fixed = set(fixed)
    s1 = fit(m1, obs, p0, [k for k in stage_keys(m1, PINHOLE_FOV_NAMES) if k not in fixed], max_iter=max_iter,
             use_known_sigma=use_known_sigma, step_sigma_tol=STAGE1_STEP_SIGMA_TOL)
    p2 = np.array([s.default for s in m2.layout.specs], float)
    for i, k in enumerate(m2.layout.keys):
        if k in m1.layout.index:
            p2[i] = s1.p[m1.layout.index[k]]
    effect_keys = [k for k in m2.layout.keys if k not in m1.layout.index]
    keys2 = stage_keys(m2, PINHOLE_FOV_NAMES + DISTORTION_NAMES) + effect_keys + list(extra_free)
    keys2 = [k for k in dict.fromkeys(keys2) if k not in fixed]
    s2 = fit(m2, obs, p2, keys2, loss=loss, f_scale=f_scale, max_iter=max_iter, use_known_sigma=use_known_sigma)
    return CalibrationResult(model=m2, obs=obs, stage1=s1, stage2=s2, nominal=nominal, meta=meta, truth=truth,
                             sensor=sensor)
