"""The IMU calibration's uncertainty budget (docs/uncertainty.md): a ``BudgetProblem`` of the uncertainty plugin.

Measurands: the 24 base parameters of ``imu-calibration/1`` (imu.md section 3), less those the data cannot
determine and the fit holds at nominal (a run log of static positions: the gyro scales and misalignments;
``describe()["held"]``). Type B inputs:

- ``gravity``: the local g the rows assume is off by x (m/s²): the true specific force is u_acc·(1 + x/g);
- ``rate_scale``: the table's rate accuracy, relative: the true rate is u_gyr·(1 + x) (and with it the
  rate-dependent row terms: u_gyr² by (1 + x)², f × ω, ω̇ and the lever-arm matrix by 1 + x, the latter
  to first order);
- the turntable's ``turntable_angle``, ``turntable_wobble``, ``turntable_levelling`` and a hand-held session's
  ``turn_angle`` (:mod:`.table_inputs`): the commanded attitudes (or turns) perturbed, the rows rebuilt from them.

The change of the outputs per unit input is a central difference of the model: over rows scaled by 1 ± h (the
model is linear in the row quantities, plugins/imu/model.py, so the difference is exact to rounding, h = 10⁻⁶), or
over the rows of the data set with its angles, axes, site or turns moved by ± h rad (the model's own table state;
truncation ~h²). For a per-segment input each segment's rows take their own column (a row's state depends on its
own samples only). Sensitivities of the estimate come from the fit's final weighted Jacobian; a Monte Carlo trial
scales the rows by the drawn g and rate scale, adds the drawn table inputs' output change (linear in the draws at
arcsec sizes) and fresh output noise at the fit's level, and refits from the estimate.
"""
from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np

from metrostand.plugins.multifov.estimator import UndeterminedParametersError
from metrostand.plugins.uncertainty.budget import Measurand
from metrostand.plugins.uncertainty.inputs import TypeBInput, from_entry

from .names import BUDGET_QUANTITIES as QUANTITIES
from . import table_inputs as T
from .calibrate import ImuFit, calibration_rows, fit, fit_dataset, row_weights, to_json
from .dataset import ImuDataset
from .model import BASE_NAMES, TRIADS, Rows, base_units

STEP = 1e-6
SCALING = ("gravity", "rate_scale")  # inputs that scale the fit's rows (the others rebuild them: .table_inputs)
# assumed values of a precision three-axis table, used only where the stand declares none (then noted on the budget)
DEFAULTS = {"turntable_angle": ("accuracy", "per_point", 1.0, "positioning accuracy ±1 arcsec per axis and position"),
            "turntable_wobble": ("wobble", "per_run", 1.0, "axis orthogonality / wobble ±1 arcsec"),
            "turntable_levelling": ("levelling", "per_run", 5.0, "base levelled to ±5 arcsec")}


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
    type_a_includes_per_point = False  # a segment's table error is not in the σ of the samples (a per-segment input adds)

    def __init__(self, ds: ImuDataset, res: ImuFit, describe: dict[str, Any] | None = None, failed_checks: list[str] = (),
                 data_files: list[Any] = ()):
        self.ds, self.res, self.g = ds, res, float(ds.site.get("g_mps2", 9.80665))
        self.notes: list[str] = []
        self._response: dict[TypeBInput, np.ndarray] = {}
        self.segments_of: dict[TypeBInput, list[str]] = {}  # a per-segment input's draws: the segment of each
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
        return (len(self.response(inp)),)

    def response(self, inp: TypeBInput) -> np.ndarray:
        """(q, n, 6) the change of the rows' model outputs (output units) per unit of each of the input's q draws."""
        if inp not in self._response:
            self._response[inp] = self._responses(inp)
        return self._response[inp]

    def _responses(self, inp: TypeBInput) -> np.ndarray:
        res = self.res
        if inp.quantity in SCALING:
            h = STEP * (self.g if inp.quantity == "gravity" else 1.0)
            up, dn = (res.model.predict(res.p, scaled_rows(res.rows, self.g, inp.quantity, x))[0] for x in (h, -h))
            return ((up - dn) / (2 * h))[None]
        T.check(inp, self.ds)
        cols = []
        for d in range(T.directions(inp)):
            up, dn = (res.model.predict(res.p, calibration_rows(T.perturbed(self.ds, inp, d, x))[0])[0] for x in (STEP, -STEP))
            cols.append((up - dn) / (2 * STEP))
        R = np.stack(cols)
        if inp.varies != "per_point":
            return R
        segment = res.rows.segment  # one column per segment: its rows only (none for a segment it does not reach)
        labels = [s for s in dict.fromkeys(segment.tolist()) for _ in range(len(R))]
        R = np.concatenate([R * (segment == s)[None, :, None] for s in dict.fromkeys(segment.tolist())])
        reach = np.any(R != 0, axis=(1, 2))
        self.segments_of[inp] = [s for s, r in zip(labels, reach) if r]
        return R[reach]

    def sensitivities(self, inp: TypeBInput) -> np.ndarray:
        dy = (self.response(inp) * self.w[None]).reshape(len(self.response(inp)), -1)[:, self.mask]
        return self.influence @ dy.T

    def default_inputs(self, declared: list[TypeBInput]) -> list[TypeBInput]:
        """Inputs the stand should declare and does not: a turntable's angle accuracy and wobble per axis and its
        levelling, at :data:`DEFAULTS` (assumed, each noted on the budget); for hand-held data, a note that the turn
        angles are taken as exact when no ``turn_angle`` is declared."""
        have = {(x.quantity, x.axis if x.quantity != "turntable_levelling" else None) for x in declared}
        if not self.ds.on_table:
            if not any(q == "turn_angle" for q, _ in have):
                self.notes.append("the turn angles of the hand-held turns are taken as exact: the stand declares no "
                                  "turn_angle input")
            return []
        out = []
        for quantity, (name, varies, arcsec, what) in DEFAULTS.items():
            for axis in (T.AXES if quantity != "turntable_levelling" else (None,)):
                if (quantity, axis) in have:
                    continue
                source = f"assumed default, the stand declares none: {what}"
                out.append(from_entry({"id": ".".join(["turntable", *([axis] if axis else []), name]), "quantity": quantity,
                                       **({"axis": axis} if axis else {}), "varies": varies, "distribution": "rectangular",
                                       "half_width": arcsec, "unit": "arcsec", "source": source}))
                self.notes.append(f"{out[-1].id}: {source} (rectangular ±{arcsec:g} arcsec, {varies})")
        return out

    def trial(self, draws: dict[TypeBInput, np.ndarray], rng: np.random.Generator) -> np.ndarray:
        res = self.res
        rows = res.rows
        y = res.y + self.noise * rng.standard_normal(res.y.shape)
        for inp, z in draws.items():
            if inp.quantity in SCALING:
                rows = scaled_rows(rows, self.g, inp.quantity, float(z[0]))
            else:
                y = y + np.tensordot(z, self.response(inp), axes=1)
        f = fit(res.model, rows, y, res.sigma_sample, res.p, res.free, known_sigma=res.known_sigma)
        return f.p[self.idx]

    def describe(self) -> dict[str, Any]:
        return {**self._describe, "dof": float(self.res.dof_total), "chi2_dof": self.res.chi2_dof,
                "type_a_dof": {t: (None if math.isinf(v) else float(v)) for t, v in zip(TRIADS, self.triad_dof)},
                "type_a": "fit covariance (imu-calibration/1)", "notes": list(self.notes)}


def measurand_keys(budget: dict[str, Any]) -> list[str]:
    """The measurands a budget of the IMU's base calibration has: every base parameter not held (``analysis.held``)."""
    held = set((budget.get("analysis") or {}).get("held") or [])
    return [k for k in BASE_NAMES if k not in held]


def load(path: str, warn: Any = None, reader: Any = None) -> ImuBudget:
    """The budget problem of IMU data (an ``imu-dataset/1`` data set or an IMU run log; ``reader``: the log as read
    already): its base calibration as ``metrostand calibrate`` fits it (a run log's undetermined parameters held,
    :func:`.runlog.held`), linearised."""
    from .runlog import imu_data

    from .checks import check, findings

    ds, held = imu_data(path, warn, reader)
    try:
        res = fit_dataset(ds, fixed=held)
    except UndeterminedParametersError as exc:
        raise exc.of(ds.path, "a budget needs a calibration: add positions or rates that reveal them") from None
    checks = check(ds, res)
    return ImuBudget(ds, res, {"result": to_json(ds, res), "checks": checks}, findings(checks), ds.files())
