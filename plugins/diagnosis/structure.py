"""Residual-structure tests of a fit: is what is left explained by image position, radius, sub-pixel
phase, an axis angle (periodogram), time or point order?

Each test regresses the normalised residuals r (2n: u, v per point, in units of the centroid σ) on
basis columns X with the fit's own Jacobian projected out (what the fitted parameters can absorb is
not structure): T = rᵀ X⊥ (X⊥ᵀ X⊥)⁺ X⊥ᵀ r ~ χ²(rank X⊥) when the model explains the data, divided by
``scale`` (χ²/dof when it exceeds 1, so that one large structure does not make every test fire).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from metrostand.plugins.multifov.model import MultiFovModel, Observations


@dataclass
class StructureTest:
    variable: str
    statistic: float
    dof: int
    p_value: float
    detail: dict

    def to_json(self) -> dict:
        return {"variable": self.variable, "statistic": self.statistic, "dof": self.dof, "p_value": self.p_value,
                "detail": self.detail}


def projector(J: np.ndarray) -> np.ndarray:
    """Orthonormal basis Q (2n, k) of the column space of a weighted Jacobian."""
    u, s, _ = np.linalg.svd(J, full_matrices=False)
    return u[:, s > 1e-10 * s[0]]


def explained(r: np.ndarray, X: np.ndarray, Q: np.ndarray) -> tuple[float, int, np.ndarray]:
    """χ² of r explained by X with Q's span removed, the rank used, and the fitted combination (2n,)."""
    Xp = X - Q @ (Q.T @ X)
    u, s, _ = np.linalg.svd(Xp, full_matrices=False)
    keep = s > 1e-8 * (s[0] if s.size and s[0] > 0 else 1.0)
    u = u[:, keep]
    c = u.T @ r
    return float(c @ c), int(keep.sum()), u @ c


def _p(stat: float, dof: int) -> float:
    from scipy.stats import chi2

    return float(chi2.sf(stat, dof)) if dof else 1.0


def _blocks(obs: Observations, cols_u: np.ndarray, cols_v: np.ndarray | None = None) -> np.ndarray:
    """Interleave per-point columns for u and v rows into (2n, m_u + m_v)."""
    n = len(obs)
    cols_v = cols_u if cols_v is None else cols_v
    X = np.zeros((2 * n, cols_u.shape[1] + cols_v.shape[1]))
    X[0::2, :cols_u.shape[1]] = cols_u
    X[1::2, cols_u.shape[1]:] = cols_v
    return X


def _per_fov(obs: Observations, cols: np.ndarray) -> np.ndarray:
    """Columns repeated per FOV (zero outside the FOV)."""
    return np.concatenate([cols * (obs.fov == f)[:, None] for f in np.unique(obs.fov)], 1)


def legendre(x: np.ndarray, degree: int) -> np.ndarray:
    """Columns (n, degree): Legendre polynomials 1..degree of x mapped onto [−1, 1]."""
    span = np.ptp(x) or 1.0
    z = 2 * (x - x.min()) / span - 1
    return np.polynomial.legendre.legvander(z, degree)[:, 1:]


def axis_sensitivity(model: MultiFovModel, p: np.ndarray, obs: Observations, axis: int, h_deg: float = 1e-4) -> np.ndarray:
    """∂(u, v)/∂θ_axis (n, 2) in px/rad, by central differences of the angles."""
    ang = obs.angles_deg.copy()
    out = []
    for sgn in (1, -1):
        a = ang.copy()
        a[:, axis] += sgn * h_deg
        o = Observations(obs.fov, a, obs.t_s, t0_fov=obs.t0_fov)
        out.append(model.predict(p, o)[0])
    return (out[0] - out[1]) / (2 * np.deg2rad(h_deg))


def period_scan(model: MultiFovModel, p: np.ndarray, obs: Observations, r: np.ndarray, Q: np.ndarray,
                w: np.ndarray, axis: int) -> dict | None:
    """Generalised periodogram of the residuals against one axis' reported angle.

    For each period P the columns are ∂uv/∂θ · sin(2πθ/P) and · cos(2πθ/P) (what an encoder error of
    that period does, linearised); returns the best period, its χ², the linear (amplitude, phase)
    estimate, the number of independent periods M (the scan's multiplicity) and the whole scan; ``None``
    when the axis takes too few distinct angles within a FOV for a periodic error to be told apart.
    """
    theta = np.deg2rad(obs.angles_deg[:, axis])
    spans, steps = [], []
    for f in np.unique(obs.fov):
        vals = np.unique(np.round(obs.angles_deg[obs.fov == f, axis], 9))
        if len(vals) >= 5:
            spans.append(np.ptp(vals))
            steps.append(np.min(np.diff(vals)))
    if not spans:
        return None
    span, step = max(spans), min(steps)
    pmin, pmax = 2.2 * step, 1.5 * span
    fmin, fmax = 1 / pmax, 1 / pmin
    # independent periods over the band, doubled: the maximum of a finely sampled scan behaves like
    # about twice the Fourier count (measured false-alarm rate in benchmarks/bench_diagnose.py)
    n_indep = max(1.0, 2.0 * (fmax - fmin) * span)
    freqs = np.linspace(fmin, fmax, int(np.ceil(6 * n_indep)) + 1)  # cycles per degree
    sens = axis_sensitivity(model, p, obs, axis) * w.reshape(-1, 2)
    theta_deg = np.rad2deg(theta)

    def stats_at(fs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        st, co = np.empty(len(fs)), np.empty((len(fs), 2))
        for i, fr in enumerate(fs):
            x = 2 * np.pi * fr * theta_deg
            X = np.column_stack([(sens * np.sin(x)[:, None]).ravel(), (sens * np.cos(x)[:, None]).ravel()])
            Xp = X - Q @ (Q.T @ X)
            co[i], *_ = np.linalg.lstsq(Xp, r, rcond=None)
            st[i] = float(r @ (Xp @ co[i]))
        return st, co

    stats, _ = stats_at(freqs)
    i = int(np.argmax(stats))
    df = freqs[1] - freqs[0] if len(freqs) > 1 else fmin
    fine = np.linspace(freqs[i] - df, freqs[i] + df, 81)  # refine: the phase needs the period well
    fstats, fcoef = stats_at(fine)
    j = int(np.argmax(fstats))
    stat, fr, (a_s, a_c) = fstats[j], fine[j], fcoef[j]
    return {"period_deg": float(1 / fr), "statistic": float(stat), "amplitude": float(np.hypot(a_s, a_c)),
            "phase": float(np.arctan2(a_c, a_s)), "n_independent": float(n_indep),
            "periods_deg": (1 / freqs).tolist(), "scan": stats.tolist()}


def scan_p_value(stat: float, dof: int, n_independent: float) -> float:
    """p of the maximum of a scan over ``n_independent`` periods: 1 − (1 − p₁)^M."""
    p1 = _p(stat, dof)
    return float(-np.expm1(n_independent * np.log1p(-p1))) if p1 < 1 else 1.0


def residual_tests(model: MultiFovModel, p: np.ndarray, obs: Observations, r: np.ndarray, J: np.ndarray,
                   w: np.ndarray, scale: float = 1.0) -> list[StructureTest]:
    """The residual-structure tests of issue 5 on normalised residuals ``r`` (2n) of the fit with Jacobian ``J``."""
    uv = model.predict(p, obs)[0]
    Q = projector(J)
    out: list[StructureTest] = []

    def add(name: str, X: np.ndarray, detail: dict | None = None) -> None:
        stat, dof, _ = explained(r, X * w[:, None], Q)
        out.append(StructureTest(name, stat / scale, dof, _p(stat / scale, dof), detail or {}))

    size = np.asarray(model.geometry.image_size_px, float)
    z = 2 * uv / size - 1
    poly = np.column_stack([z[:, 0] ** i * z[:, 1] ** j for i in range(5) for j in range(5 - i) if i + j >= 1])
    add("image_position", _blocks(obs, _per_fov(obs, poly)), {"basis": "2-D polynomial to degree 4 per FOV"})
    centre = np.array([[model.fov_values(p, f)[k] for k in ("x0", "y0")] for f in obs.fov])
    d = uv - centre
    rad = np.linalg.norm(d, axis=1)
    unit = d / np.maximum(rad, 1e-9)[:, None]
    powers = np.column_stack([(rad / rad.max()) ** k for k in range(1, 8)])
    X = np.column_stack([radial(unit, (obs.fov == f)[:, None] * powers) for f in np.unique(obs.fov)])
    add("radius", X, {"basis": "radial component, powers 1..7 of the radius, per FOV"})
    ph = 2 * np.pi * (uv % 1.0)
    add("subpixel_phase", _blocks(obs, np.column_stack([np.sin(ph[:, 0]), np.cos(ph[:, 0])]),
                                  np.column_stack([np.sin(ph[:, 1]), np.cos(ph[:, 1])])),
        {"basis": "sin, cos of 2π frac(u) on u, of 2π frac(v) on v"})
    for k, axis in enumerate(("outer", "middle", "inner")):
        scan = period_scan(model, p, obs, r, Q, w, k)
        if scan is None:
            out.append(StructureTest(f"{axis}_angle", 0.0, 0, 1.0, {"note": "too few distinct angles within a FOV"}))
            continue
        stat = scan["statistic"] / scale
        out.append(StructureTest(f"{axis}_angle", stat, 2, scan_p_value(stat, 2, scan["n_independent"]),
                                 {"period_deg": scan["period_deg"], "n_independent": scan["n_independent"],
                                  "periods_deg": scan["periods_deg"], "scan": scan["scan"]}))
    tl = legendre(obs.t_s, 3)
    add("time", _blocks(obs, _per_fov(obs, tl)), {"basis": "Legendre polynomials 1..3 of time per FOV, u and v"})
    order = np.lexsort((obs.t_s, obs.fov))
    rr = r.reshape(-1, 2)[order]
    same = obs.fov[order][1:] == obs.fov[order][:-1]
    rho = float(np.sum(rr[1:] * rr[:-1] * same[:, None]) / np.sum(rr**2))
    zscore = rho * np.sqrt(2 * same.sum())
    from scipy.stats import norm

    out.append(StructureTest("point_order", zscore**2 / scale, 1, float(2 * norm.sf(abs(zscore) / np.sqrt(scale))),
                             {"lag1_autocorrelation": rho}))
    return out


def radial(unit: np.ndarray, m: np.ndarray) -> np.ndarray:
    """Columns (2n, k): the radial unit vector times each column of m."""
    X = np.zeros((2 * len(unit), m.shape[1]))
    X[0::2] = unit[:, :1] * m
    X[1::2] = unit[:, 1:] * m
    return X
