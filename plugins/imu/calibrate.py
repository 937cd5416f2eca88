"""The IMU calibration: the 24 base parameters (and any catalogue effects) by weighted least squares.

Rows are block means of the calibration samples (:meth:`.dataset.ImuDataset.rows`), weighted by
√n / σ with σ the per-sample white noise of each triad (the descriptor's, else the scatter within the
static segments). Start: per triad the linear least-squares solution of y = A u + b (exact for the base
model, A = D (I + N)), effects at zero; then Levenberg–Marquardt (``scipy.optimize.least_squares``) with
the model's analytic Jacobian. Covariance (JᵀJ)⁻¹ of the weighted Jacobian; the Cramér–Rao bound is
that of the stated σ; when σ came from the data, each triad's rows are also scaled by its χ²/dof when
that exceeds 1 (the model's misfit widens the σ, it never narrows it).
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from metrostand.plugins.multifov.estimator import UndeterminedParametersError, check_fixed

from .dataset import ImuDataset, first_samples
from .model import BASE_NAMES, Effect, ImuModel, Rows, base_units, inverse, triad_matrix

FORMAT = "imu-calibration/1"
RANK_TOL = 1e-9  # smallest singular value of the column-normalised Jacobian, relative to the largest, that
# still determines its direction (cond(JᵀJ) < 1e18 would leave no correct digit in double precision)


@dataclass
class ImuFit:
    """One fit: full vector ``p`` over ``keys``; ``free`` mask; ``cov`` (k, k) over the free keys;
    ``sigma`` / ``crb_sigma`` full length (0 for held parameters); χ² and dof per triad; ``residuals``
    (n, 6) of the rows (output units; NaN where a triad's row is unused)."""

    model: ImuModel
    rows: Rows
    y: np.ndarray
    p: np.ndarray
    keys: list[str]
    free: np.ndarray
    cov: np.ndarray
    sigma: np.ndarray
    crb_sigma: np.ndarray
    crb_cov: np.ndarray
    chi2: np.ndarray
    dof: np.ndarray
    residuals: np.ndarray
    weighted_jac: np.ndarray
    sigma_sample: np.ndarray
    known_sigma: bool
    nfev: int
    seconds: float

    @property
    def free_keys(self) -> list[str]:
        return [k for k, f in zip(self.keys, self.free) if f]

    @property
    def chi2_total(self) -> float:
        return float(self.chi2.sum())

    @property
    def dof_total(self) -> int:
        return int(self.dof.sum())

    @property
    def chi2_dof(self) -> float:
        return self.chi2_total / max(1, self.dof_total)

    def value(self, key: str) -> float:
        return float(self.p[self.keys.index(key)])


def row_weights(rows: Rows, sigma: np.ndarray) -> np.ndarray:
    """(n, 6) √n/σ where a triad's row is used, else 0."""
    w = np.sqrt(rows.n)[:, None] / np.repeat(sigma, 3)[None, :]
    return w * np.repeat(rows.use, 3, axis=1)


def linear_start(rows: Rows, y: np.ndarray, scales: np.ndarray) -> np.ndarray:
    """The base vector of y = A u + b solved per triad by linear least squares (nominal where undetermined)."""
    p = np.zeros(24)
    for t in range(2):
        p[12 * t: 12 * t + 3] = scales[t]
        used = rows.use[:, t]
        u = (rows.u_acc, rows.u_gyr)[t][used]
        X = np.column_stack([u, np.ones(len(u))])
        if len(u) < 4 or np.linalg.matrix_rank(X) < 4:
            continue
        coef, *_ = np.linalg.lstsq(X, y[used, 3 * t: 3 * t + 3], rcond=None)
        A, b = coef[:3].T, coef[3]
        d = np.diag(A).copy()
        N = A / d[:, None]
        p[12 * t: 12 * t + 3] = d
        p[12 * t + 3: 12 * t + 9] = [N[0, 1], N[0, 2], N[1, 0], N[1, 2], N[2, 0], N[2, 1]]
        p[12 * t + 9: 12 * t + 12] = b
    return p


def fit(model: ImuModel, rows: Rows, y: np.ndarray, sigma: np.ndarray, p0: np.ndarray, free: np.ndarray,
        known_sigma: bool = True) -> ImuFit:
    """Weighted least squares of the free entries of ``p0``; UndeterminedParametersError names what the
    rows cannot determine."""
    from scipy.optimize import least_squares

    t0 = time.perf_counter()
    keys = model.keys(rows)
    w = row_weights(rows, sigma)
    mask = w.ravel() > 0
    idx = np.flatnonzero(free)
    p = p0.copy()

    def resid(q: np.ndarray) -> np.ndarray:
        p[idx] = q
        return ((model.predict(p, rows)[0] - y) * w).ravel()[mask]

    def jac(q: np.ndarray) -> np.ndarray:
        p[idx] = q
        J = model.predict(p, rows, jac=True)[1][:, :, idx] * w[:, :, None]
        return J.reshape(-1, len(idx))[mask]

    J0 = jac(p0[idx])
    norm = np.linalg.norm(J0, axis=0)
    s = np.linalg.svd(J0 / np.where(norm > 0, norm, 1.0), compute_uv=False) if len(idx) else np.ones(1)
    if len(idx) > mask.sum() or np.any(norm == 0) or s.min() < RANK_TOL * s.max():
        names = _undetermined(J0, norm, [keys[i] for i in idx])
        raise UndeterminedParametersError(names, f"the data cannot determine {', '.join(names)}")
    sol = least_squares(resid, p0[idx], jac=jac, method="lm" if mask.sum() >= len(idx) else "trf",
                        x_scale="jac", xtol=1e-12, ftol=1e-12, gtol=1e-12)
    p[idx] = sol.x
    pred = model.predict(p, rows)[0]
    r = y - pred
    rw = (r * w)
    chi2 = np.array([np.sum(rw[:, 3 * t: 3 * t + 3] ** 2) for t in range(2)])
    J = jac(sol.x)
    triad_of_row = np.repeat(np.array([[0, 0, 0, 1, 1, 1]]), len(rows), axis=0).ravel()[mask]
    k_t = np.array([np.sum(np.any(J[triad_of_row == t] != 0, axis=0)) for t in range(2)])
    dof = np.array([np.sum(triad_of_row == t) for t in range(2)]) - k_t
    crb_cov = _inv_normal(J)
    if known_sigma:
        cov = crb_cov
    else:
        scale = np.sqrt(np.maximum(1.0, chi2 / np.maximum(dof, 1)))
        cov = _inv_normal(J / scale[triad_of_row][:, None])
    sig, crb = np.zeros(len(p)), np.zeros(len(p))
    sig[idx] = np.sqrt(np.diag(cov))
    crb[idx] = np.sqrt(np.diag(crb_cov))
    r[~np.repeat(rows.use, 3, axis=1)] = np.nan
    return ImuFit(model, rows, y, p.copy(), keys, free.copy(), cov, sig, crb, crb_cov, chi2, dof, r, J,
                  sigma, known_sigma, int(sol.nfev), time.perf_counter() - t0)


def _inv_normal(J: np.ndarray) -> np.ndarray:
    norm = np.linalg.norm(J, axis=0)
    norm[norm == 0] = 1.0
    Jn = J / norm
    return np.linalg.inv(Jn.T @ Jn) / np.outer(norm, norm)


def _undetermined(J: np.ndarray, norm: np.ndarray, names: Sequence[str]) -> list[str]:
    if np.any(norm == 0):
        return [n for n, v in zip(names, norm) if v == 0]
    _, s, vt = np.linalg.svd(J / norm, full_matrices=True)
    null = vt[np.r_[s < RANK_TOL * s.max(), np.ones(vt.shape[0] - len(s), bool)]]
    return [n for n, v in zip(names, np.abs(null).max(axis=0)) if v > 0.1]


def start_vector(model: ImuModel, rows: Rows, y: np.ndarray, scales: np.ndarray,
                 init: dict[str, float] | None = None) -> np.ndarray:
    """The linear start of the base parameters, then the effects' parameters at ``init`` or 0."""
    keys = model.keys(rows)
    p = np.concatenate([linear_start(rows, y, scales), np.zeros(len(keys) - 24)])
    index = {k: i for i, k in enumerate(keys)}
    for k, v in (init or {}).items():
        if k in index:
            p[index[k]] = v
    return p


def effect_init(effects: Sequence[Effect], ds: ImuDataset) -> dict[str, float]:
    """Starting values of effects that are not small: the site's latitude for the Earth rate."""
    return {"earth_rate.latitude_deg": float(ds.site.get("latitude_deg", 45.0))} if any(
        e.id == "earth_rate" for e in effects) else {}


def calibration_rows(ds: ImuDataset, keep: np.ndarray | None = None) -> tuple[Rows, np.ndarray]:
    """The rows the calibration fits (the data set's block means less its test rows) and their mean outputs."""
    rows, y = ds.rows(keep)
    cal = ~rows.test
    return rows.subset(cal), y[cal]


def fit_dataset(ds: ImuDataset, effects: Sequence[Effect] = (), *, keep: np.ndarray | None = None,
                fixed: Sequence[str] = (), p_start: dict[str, float] | None = None) -> ImuFit:
    """Fit the calibration rows of a data set (``keep``: samples to use; ``fixed``: keys held at their start)."""
    rows, y = calibration_rows(ds, keep)
    sigma, source = ds.sigma()
    model = ImuModel(list(effects))
    p0 = start_vector(model, rows, y, ds.nominal_scales, {**effect_init(effects, ds), **(p_start or {})})
    keys = model.keys(rows)
    check_fixed(fixed, keys)
    free = np.array([k not in fixed for k in keys])
    return fit(model, rows, y, sigma, p0, free, known_sigma=source == "descriptor")


# --------------------------------------------------------------------------------------------------
# Metrics and the JSON document
# --------------------------------------------------------------------------------------------------
def calibrated(ds: ImuDataset, p: np.ndarray) -> np.ndarray:
    """All samples' calibrated outputs (n, 6): the base inverse of imu.md section 3 (SI: m/s², rad/s)."""
    return np.concatenate([inverse(p, 0, ds.y[:, :3]), inverse(p, 1, ds.y[:, 3:])], axis=1)


def segment_metrics(ds: ImuDataset, p: np.ndarray, roles: Sequence[str] = ("cal", "test")) -> list[dict[str, Any]]:
    """Per segment and role: statics' calibrated specific force (mean magnitude against g, RMS of the vector
    residual against the nominal specific force) and turns' calibrated angle against the known one."""
    rep, run = ds.runs()
    g = float(ds.site.get("g_mps2", 9.81))
    dt = 1.0 / ds.sample_rate_hz
    labels, code = ds.codes("segment")
    first = first_samples(code, len(labels))
    key = 2 * code + (ds.role == "test")
    size = 2 * len(labels)
    count = np.bincount(key, minlength=size)
    # the inverse is affine: the calibrated mean of a group is the inverse of its mean output
    y_mean = np.stack([np.bincount(key, ds.y[:, c], minlength=size) for c in range(6)], axis=1) / np.maximum(count, 1)[:, None]
    u_total = np.concatenate([inverse(p, 0, y_mean[:, :3]), inverse(p, 1, y_mean[:, 3:])], axis=1) * count[:, None]

    key_run = np.zeros(len(rep), np.int64)
    key_run[run] = key  # a run lies within one segment and role

    def run_total(v: np.ndarray) -> np.ndarray:
        return np.stack([np.bincount(key_run, v[:, c] * rep.n, minlength=size) for c in range(3)], axis=1)

    sums = {"acc": u_total[:, :3], "gyr": u_total[:, 3:], "f": run_total(rep.u_acc), "w": run_total(rep.u_gyr)}
    out = []
    for li in np.argsort(first):
        label, kind = str(labels[li]), str(ds.kind[first[li]])
        for ri, role in enumerate(("cal", "test")):
            k = 2 * li + ri
            if role not in roles or not count[k] or kind not in ("static", "rate", "rotation"):
                continue
            row: dict[str, Any] = {"segment": label, "kind": kind, "role": role, "samples": int(count[k])}
            if kind == "static":
                mean = sums["acc"][k] / count[k]
                row["specific_force_mps2"] = float(np.linalg.norm(mean))
                row["magnitude_error_mps2"] = float(np.linalg.norm(mean) - g)
                row["specific_force_rms_mps2"] = float(np.sqrt(np.mean((mean - sums["f"][k] / count[k]) ** 2)))
            else:
                true, meas = sums["w"][k] * dt, sums["gyr"][k] * dt
                axis = true / max(np.linalg.norm(true), 1e-300)
                row["angle_deg"] = float(np.rad2deg(meas @ axis))
                row["expected_deg"] = float(np.rad2deg(np.linalg.norm(true)))
                row["angle_error_deg"] = row["angle_deg"] - row["expected_deg"]
                row["rotation_angle_rms_deg"] = float(np.rad2deg(np.sqrt(np.mean((meas - true) ** 2))))
            out.append(row)
    return out


def _rms(rows: list[dict[str, Any]], key: str, role: str) -> float | None:
    v = [r[key] for r in rows if key in r and r["role"] == role]
    return float(np.sqrt(np.mean(np.square(v)))) if v else None


def to_json(ds: ImuDataset, res: ImuFit, effects: Sequence[Effect] = ()) -> dict[str, Any]:
    """The ``imu-calibration/1`` document."""
    units = base_units(ds.units)
    params: dict[str, Any] = {}
    effect_units = {f"{e.id}.{n}": e.unit(n) for e in effects for n in e.names(res.rows)}
    for i, k in enumerate(res.keys):
        params[k] = {"value": float(res.p[i]), "sigma": float(res.sigma[i]), "crb_sigma": float(res.crb_sigma[i]),
                     "unit": units.get(k) or effect_units.get(k, ""), "fixed": not bool(res.free[i])}
    fk = res.free_keys
    sd = np.sqrt(np.diag(res.cov))
    segs = segment_metrics(ds, res.p)
    truth = (ds.truth or {}).get("parameters")
    doc: dict[str, Any] = {
        "format": FORMAT,
        "name": ds.name,
        "sensor": {"name": str(ds.sensor.get("name") or ""), "serial": str(ds.sensor.get("serial") or "")},
        "source": str(ds.path) if ds.path else ds.name,
        "units": ds.units,
        "effects": [e.id for e in effects],
        "parameters": params,
        "covariance": {"keys": fk, "matrix": res.cov.tolist()},
        "correlation": {"keys": fk, "matrix": (res.cov / np.outer(sd, sd)).tolist()},
        "inverse": _inverse_doc(res.p, ds.units),
        "metrics": {
            "chi2": {"acc": float(res.chi2[0]), "gyr": float(res.chi2[1])},
            "dof": {"acc": int(res.dof[0]), "gyr": int(res.dof[1])},
            "chi2_dof": {t: float(res.chi2[i] / max(1, res.dof[i])) for i, t in enumerate(("acc", "gyr"))},
            "noise_sigma": {"acc": float(res.sigma_sample[0]), "gyr": float(res.sigma_sample[1]),
                            "source": "descriptor" if res.known_sigma else "static_scatter"},
            "static_specific_force_rms_mps2": {r: _rms(segs, "specific_force_rms_mps2", r) for r in ("cal", "test")},
            "rotation_angle_rms_deg": {r: _rms(segs, "rotation_angle_rms_deg", r) for r in ("cal", "test")},
            "segments": segs,
        },
        "solver": {"method": "Levenberg-Marquardt (scipy.optimize.least_squares, analytic Jacobian) from the linear solution",
                   "rows": int(len(res.rows)), "samples": int(res.rows.n.sum()), "nfev": res.nfev,
                   "solve_seconds": res.seconds},
    }
    if truth:
        doc["truth"] = {k: float(v) for k, v in truth.items()}
    return doc


def _inverse_doc(p: np.ndarray, units: dict[str, str]) -> dict[str, Any]:
    """u = C (y − b) per triad, C = (I + N)⁻¹ D⁻¹ (u in SI: m/s², rad/s; y in output units)."""
    out: dict[str, Any] = {"equation": "u = C (y - b)"}
    for t, name in enumerate(("acc", "gyr")):
        d, m, b = triad_matrix(p, t)
        out[name] = {"C": np.linalg.solve(m, np.diag(1.0 / d)).tolist(), "b": b.tolist(), "y_unit": units[name],
                     "u_unit": ("m/s^2", "rad/s")[t]}
    return out


def calibrate(ds: ImuDataset, effects: Sequence[Effect] = ()) -> tuple[ImuFit, dict[str, Any]]:
    """Fit and document."""
    res = fit_dataset(ds, effects)
    return res, to_json(ds, res, effects)


__all__ = ["BASE_NAMES", "ImuFit", "calibrate", "fit", "fit_dataset", "to_json", "segment_metrics", "calibrated"]
