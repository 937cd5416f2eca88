"""Weighted least squares on :meth:`MultiFovModel.predict` — a stand-in with the API of the project's
estimator (``multifov.estimator.fit``), used until that lands; then this module goes.

Residuals are weighted by each centroid's σ (``obs.sigma_px``), so χ² is in units of the known noise.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from metrostand.plugins.multifov.model import MultiFovModel, Observations


class UndeterminedParametersError(ValueError):
    """The data cannot determine the parameters named in ``names``."""

    def __init__(self, names: Sequence[str]):
        self.names = list(names)
        super().__init__("the data cannot determine: " + ", ".join(self.names))


@dataclass
class FitResult:
    p: np.ndarray
    keys: list[str]
    free: list[str]
    cov: np.ndarray  # of the free parameters, σ² from the residuals (n − k)
    sigma: np.ndarray
    crb_sigma: np.ndarray | None
    residuals_px: np.ndarray  # (n, 2) measured − predicted
    rms_px: float
    chi2: float  # with the known σ of each centroid
    dof: int
    chi2_dof: float
    iterations: int
    nfev: int
    seconds: float
    jac: np.ndarray  # weighted, free columns (2n, k)


def fit(model: MultiFovModel, obs: Observations, p0: np.ndarray, free: Sequence[str], *,
        loss: str = "linear", f_scale: float | None = None, max_nfev: int = 100) -> FitResult:
    from scipy.optimize import least_squares

    t0 = time.perf_counter()
    idx = np.array([model.layout.index[k] for k in free])
    scale = model.layout.scales()[idx]
    w = 1.0 / np.repeat(obs.sigma_px, 2)
    meas = obs.uv_px.ravel()

    def full(x: np.ndarray) -> np.ndarray:
        p = np.array(p0, float)
        p[idx] = x * scale
        return p

    def res(x: np.ndarray) -> np.ndarray:
        return (model.predict(full(x), obs)[0].ravel() - meas) * w

    def jac(x: np.ndarray) -> np.ndarray:
        J = model.predict(full(x), obs, jac=True)[1].reshape(-1, model.layout.size)[:, idx]
        return J * (w[:, None] * scale[None, :])

    x0 = np.asarray(p0, float)[idx] / scale
    _check_rank(jac(x0), list(free))
    sol = least_squares(res, x0, jac=jac, method="lm" if loss == "linear" else "trf", loss=loss,
                        f_scale=f_scale or 1.0, max_nfev=max_nfev, xtol=1e-12, ftol=1e-12, gtol=1e-12)
    p = full(sol.x)
    J = jac(sol.x)
    _check_rank(J, list(free))
    r = sol.fun
    chi2 = float(r @ r)
    dof = max(len(r) - len(idx), 1)
    inv = np.linalg.pinv(J.T @ J)
    crb = inv / np.outer(1 / scale, 1 / scale)
    cov = crb * chi2 / dof
    resid = -(r / w).reshape(-1, 2)
    return FitResult(p, list(model.layout.keys), list(free), cov, np.sqrt(np.diag(cov)), np.sqrt(np.diag(crb)),
                     resid, float(np.sqrt(np.mean(np.sum(resid**2, 1)))), chi2, dof, chi2 / dof,
                     int(getattr(sol, "njev", 0) or 0), int(sol.nfev), time.perf_counter() - t0, J / scale[None, :])


def _check_rank(J: np.ndarray, names: list[str], rtol: float = 1e-9) -> None:
    norms = np.linalg.norm(J, axis=0)
    bad = [names[i] for i in np.flatnonzero(norms == 0)]
    if bad:
        raise UndeterminedParametersError(bad)
    _, s, vt = np.linalg.svd(J / norms, full_matrices=False)
    weak = s < rtol * s[0]
    if weak.any():
        comp = np.abs(vt[weak]).max(0)
        raise UndeterminedParametersError([names[i] for i in np.flatnonzero(comp > 0.1)])
