"""The IMU calibration's uncertainty budget (docs/uncertainty.md): a ``BudgetProblem`` of the uncertainty plugin.

Measurands: the 24 base parameters of ``imu-calibration/1`` (imu.md section 3), less those the data cannot
determine and the fit holds at nominal (a run log of static positions: the gyro scales and misalignments;
``describe()["held"]``). Type B inputs, both per run:

- ``gravity``: the local g the rows assume is off by x (m/s²): the true specific force is u_acc·(1 + x/g);
- ``rate_scale``: the table's rate accuracy, relative: the true rate is u_gyr·(1 + x) (and with it the
  rate-dependent row terms: u_gyr² by (1 + x)², f × ω, ω̇ and the lever-arm matrix by 1 + x, the latter
  to first order).

The change of the outputs per unit input is a central difference of the model over rows scaled by 1 ± h:
the model is linear in the row quantities (plugins/imu/model.py), so the difference is exact to
rounding (h = 10⁻⁶). Sensitivities of the estimate come from the fit's final weighted Jacobian; a Monte
Carlo trial scales the rows by the drawn inputs, adds fresh output noise at the fit's level and refits
from the estimate.
"""
from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np

from metrostand.plugins.uncertainty.budget import Measurand
from metrostand.plugins.uncertainty.inputs import TypeBInput

from . import BUDGET_QUANTITIES as QUANTITIES
from .calibrate import ImuFit, fit, fit_dataset, row_weights
from .dataset import ImuDataset
from .model import BASE_NAMES, TRIADS, Rows, base_units

STEP = 1e-6


def scaled_rows(rows: Rows, g: float, quantity: str, x: float) -> Rows:
    """The rows as they are when input ``quantity`` is ``x`` (``gravity``: m/s² added to the local ``g``)."""
    if quantity == "gravity":
        s = 1.0 + x / g
        return replace(rows, u_acc=rows.u_acc * s, uu_acc=rows.uu_acc * s * s)
    s = 1.0 + x  # rate_scale
    return replace(rows, u_gyr=rows.u_gyr * s, uu_gyr=rows.uu_gyr * s * s, du_acc=rows.du_acc * s,
                   du_gyr=rows.du_gyr * s, lever=rows.lever * s)


def sigma_dof(ds: ImuDataset, res: ImuFit) -> np.ndarray:
    """(2,) the degrees of freedom of each triad's per-sample σ as the fit's covariance uses it, the ν of its
    Type A uncertainty (JCGM 100 G.3.3, G.4.1): the triad's own fit dof when its χ²/dof widens σ (σ² ∝ χ²/dof:
    k = t₀.₉₇₅ of that dof, not of both triads' pooled), the static scatter's (every static calibration sample
    less one mean per averaging block, three axes pooled) when σ is that scatter, infinite for the descriptor's
    stated σ (the Cramér–Rao bound)."""
    if res.known_sigma:
        return np.full(2, math.inf)
    static = (ds.kind == "static") & (ds.role == "cal")
    scatter = 3.0 * max(1, int(static.sum()) - len(np.unique(ds.block_keys()[static])))
    widened = res.chi2 > np.maximum(res.dof, 1)
    return np.where(widened, res.dof.astype(float), scatter)


class ImuBudget:
    """The :class:`~metrostand.plugins.uncertainty.budget.BudgetProblem` of an IMU calibration."""

    quantities = QUANTITIES
    type_a_includes_per_point = False  # both inputs are per run

    def __init__(self, ds: ImuDataset, res: ImuFit, describe: dict[str, Any] | None = None, failed_checks: list[str] = (),
                 data_files: list[Any] = ()):
        self.res, self.g = res, float(ds.site.get("g_mps2", 9.80665))
        self.failed_checks, self.data_files = list(failed_checks), list(data_files)
        self.w = row_weights(res.rows, res.sigma_sample)  # the fit's weights
        self.mask = self.w.ravel() > 0
        w = self.w
        if not res.known_sigma:  # as the fit's covariance: each triad's noise widened by its χ²/dof when above 1
            w = w / np.repeat(np.sqrt(np.maximum(1.0, res.chi2 / np.maximum(res.dof, 1))), 3)[None, :]
        self.triad_dof = sigma_dof(ds, res)
        self.noise = np.where(w > 0, 1.0 / np.where(w > 0, w, 1.0), 0.0)  # 1σ of each row's mean output
        units = base_units(ds.units)
        names = [k for k in BASE_NAMES if res.free[res.keys.index(k)]]  # a held parameter is no measurand
        self.idx = [res.keys.index(k) for k in names]
        self.dof_a = np.array([self.triad_dof[TRIADS.index(k.split(".")[0])] for k in names], float)
        self._measurands = [Measurand(k, units[k], float(res.p[i])) for k, i in zip(names, self.idx)]
        fidx = np.flatnonzero(res.free)
        pos = {int(i): j for j, i in enumerate(fidx)}
        G = np.zeros((len(self._measurands), len(fidx)))
        for r, i in enumerate(self.idx):
            if i in pos:
                G[r, pos[i]] = 1.0
        J = res.weighted_jac
        norm = np.linalg.norm(J, axis=0)
        norm[norm == 0] = 1.0
        Jn = J / norm
        ninv = np.linalg.inv(Jn.T @ Jn) / np.outer(norm, norm)
        self.type_a_u = np.sqrt(np.clip(np.einsum("ij,jk,ik->i", G, res.cov, G), 0.0, None))
        self.influence = G @ ninv @ J.T  # measurand change per weighted output change (masked rows)
        self._describe = {"dataset": ds.summary(), "analysis": "imu-calibration/1 base parameters",
                          "held": [k for k in BASE_NAMES if k not in names], **(describe or {})}

    @property
    def measurands(self) -> list[Measurand]:
        return self._measurands

    def type_a(self) -> tuple[np.ndarray, np.ndarray]:
        """u_A per measurand and, per measurand, the dof of its triad's σ (:func:`sigma_dof`)."""
        return self.type_a_u, self.dof_a

    def draw_size(self, inp: TypeBInput) -> tuple[int, ...]:
        return (1,)

    def sensitivities(self, inp: TypeBInput) -> np.ndarray:
        res = self.res
        up = res.model.predict(res.p, scaled_rows(res.rows, self.g, inp.quantity, STEP * self._unit(inp)))[0]
        dn = res.model.predict(res.p, scaled_rows(res.rows, self.g, inp.quantity, -STEP * self._unit(inp)))[0]
        dy = (up - dn) / (2 * STEP * self._unit(inp)) * self.w
        return (self.influence @ dy.ravel()[self.mask])[:, None]

    def _unit(self, inp: TypeBInput) -> float:
        return self.g if inp.quantity == "gravity" else 1.0

    def trial(self, draws: dict[TypeBInput, np.ndarray], rng: np.random.Generator) -> np.ndarray:
        res = self.res
        rows = res.rows
        for inp, z in draws.items():
            rows = scaled_rows(rows, self.g, inp.quantity, float(z[0]))
        y = res.y + self.noise * rng.standard_normal(res.y.shape)
        f = fit(res.model, rows, y, res.sigma_sample, res.p, res.free, known_sigma=res.known_sigma)
        return f.p[self.idx]

    def describe(self) -> dict[str, Any]:
        return {**self._describe, "dof": float(self.res.dof_total), "chi2_dof": self.res.chi2_dof,
                "type_a_dof": {t: (None if math.isinf(v) else float(v)) for t, v in zip(TRIADS, self.triad_dof)},
                "type_a": "fit covariance (imu-calibration/1)"}


def load(path: str, warn: Any = None, reader: Any = None) -> ImuBudget:
    """The budget problem of IMU data (an ``imu-dataset/1`` data set or an IMU run log; ``reader``: the log as read
    already): its base calibration as ``metrostand calibrate`` fits it (a run log's undetermined parameters held,
    :func:`.runlog.held`), linearised."""
    from metrostand.errors import UserError
    from metrostand.plugins.multifov.estimator import UndeterminedParametersError

    from .calibrate import to_json
    from .runlog import imu_data

    from .checks import check, findings

    ds, held = imu_data(path, warn, reader)
    try:
        res = fit_dataset(ds, fixed=held)
    except UndeterminedParametersError as exc:
        raise UserError(str(exc), file=ds.path, hint="a budget needs a calibration: add positions or rates that reveal them") from None
    checks = check(ds, res)
    return ImuBudget(ds, res, {"result": to_json(ds, res), "checks": checks}, findings(checks), ds.files())
