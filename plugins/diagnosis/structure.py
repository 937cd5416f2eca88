"""Residual-structure tests of a fit: is what is left explained by image position, radius, sub-pixel
phase, an axis angle (periodogram), time or point order?

Each test regresses the normalised residuals r (2n: u, v per point, in units of the centroid σ) on
basis columns X with the fit's own Jacobian projected out (what the fitted parameters can absorb is
not structure): T = rᵀ X⊥ (X⊥ᵀ X⊥)⁺ X⊥ᵀ r ~ χ²(rank X⊥) when the model explains the data, divided by
``scale`` (χ²/dof when it exceeds 1, so that one large structure does not make every test fire).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from metrostand.plugins.multifov.model import MultiFovModel, Observations


@dataclass
class StructureTest:
    """One residual-structure test. ``size_px``: RMS per coordinate (px) of the structure the basis fits
    after the model's own Jacobian is removed; ``signal``: that structure before the removal (2n,
    normalised), i.e. what the data would hold if the structure were real (for the bias it can hide)."""

    variable: str
    statistic: float
    dof: int
    p_value: float
    detail: dict
    size_px: float = 0.0
    signal: np.ndarray | None = field(default=None, repr=False)

    def to_json(self) -> dict:
        return {"variable": self.variable, "statistic": self.statistic, "dof": self.dof, "p_value": self.p_value,
                "size_px": self.size_px, "detail": self.detail}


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


FULL_TURN_DEG = 360.0
SHORTEST_PERIOD_STEPS = 1.05  # a period of one sampling step looks like a constant: stop just above it
RESOLVED_PERIOD_STEPS = 2.2  # periods of at least 2.2 steps are sampled densely enough to tell from their aliases
ALIAS_LEVEL = 0.01  # two periods whose fits differ by less than χ²₁(1 − 0.01) cannot be told apart
VISIBLE_FRACTION = 0.1  # see residual_tests: the hidden part of a structure is extrapolated at most 10 ×
MAX_ALIASES = 12  # peaks refined and reported; in noise alone every local maximum is an "alias" of the best


def period_scan(model: MultiFovModel, p: np.ndarray, obs: Observations, r: np.ndarray, Q: np.ndarray,
                w: np.ndarray, axis: int) -> dict | None:
    """Generalised periodogram of the residuals against one axis' reported angle.

    For each period P the columns are ∂uv/∂θ · sin(2πθ/P) and · cos(2πθ/P) (what an encoder error of
    that period does, linearised). The scan covers every period the sampling can carry, from just above
    the finest step between the axis' distinct angles within a FOV up to a full turn; periods shorter
    than 2.2 steps (or sampled at a handful of stations) have aliases, so every local maximum that fits
    as well as the best (statistic within χ²₁(0.99) × the scale of what is left) is returned too.

    Returns the named period (the longest of those aliases: the one sampled most densely), its χ², the
    linear (amplitude, phase) estimate, the number of independent periods M (the scan's multiplicity),
    ``aliases`` (period, statistic; best fit first), the band and the whole scan; ``None`` when the axis takes fewer than 3 distinct angles within every FOV.
    """
    from scipy.stats import chi2

    theta = np.deg2rad(obs.angles_deg[:, axis])
    spans, steps = [], []
    for f in np.unique(obs.fov):
        vals = np.unique(np.round(obs.angles_deg[obs.fov == f, axis], 9))
        if len(vals) >= 3:
            spans.append(np.ptp(vals))
            steps.append(np.min(np.diff(vals)))
    if not spans:
        return None
    span, step = max(spans), min(steps)
    pmin, pmax = SHORTEST_PERIOD_STEPS * step, FULL_TURN_DEG
    fmin, fmax = 1 / pmax, 1 / pmin
    # independent periods over the band, doubled: the maximum of a finely sampled scan behaves like
    # about twice the Fourier count (measured false-alarm rate in benchmarks/bench_diagnose.py)
    n_indep = max(1.0, 2.0 * (fmax - fmin) * span)
    freqs = np.linspace(fmin, fmax, int(np.ceil(6 * n_indep)) + 1)  # cycles per degree
    sens = axis_sensitivity(model, p, obs, axis) * w.reshape(-1, 2)
    theta_deg = np.rad2deg(theta)

    # per point: the u and v rows share sin/cos(2πfθ), so sums over the 2n rows fold onto the n points
    Su, Sv = sens[:, 0], sens[:, 1]
    QS = Q[0::2] * Su[:, None] + Q[1::2] * Sv[:, None]  # (n, k): Qᵀ (S ∘ x) = QSᵀ x
    S2 = Su * Su + Sv * Sv
    rS = r[0::2] * Su + r[1::2] * Sv
    Qr = Q.T @ r

    def stats_at(fs: np.ndarray, chunk: int = 512) -> tuple[np.ndarray, np.ndarray]:
        """Statistic and coefficients (sin, cos) at each frequency, by 2 × 2 normal equations."""
        st, co = np.empty(len(fs)), np.empty((len(fs), 2))
        for a in range(0, len(fs), chunk):
            x = 2 * np.pi * theta_deg[:, None] * fs[None, a:a + chunk]  # (n, F)
            sn, cs = np.sin(x), np.cos(x)
            qs, qc = QS.T @ sn, QS.T @ cs  # (k, F)
            g11 = S2 @ (sn * sn) - np.sum(qs * qs, 0)
            g12 = S2 @ (sn * cs) - np.sum(qs * qc, 0)
            g22 = S2 @ (cs * cs) - np.sum(qc * qc, 0)
            b1, b2 = rS @ sn - Qr @ qs, rS @ cs - Qr @ qc
            det = g11 * g22 - g12 * g12
            ok = det > 1e-12 * np.maximum(g11 * g22, 1e-300)
            det = np.where(ok, det, 1.0)
            c1 = np.where(ok, (g22 * b1 - g12 * b2) / det, 0.0)
            c2 = np.where(ok, (g11 * b2 - g12 * b1) / det, 0.0)
            st[a:a + chunk] = c1 * b1 + c2 * b2
            co[a:a + chunk] = np.column_stack([c1, c2])
        return st, co

    stats, _ = stats_at(freqs)
    df = freqs[1] - freqs[0] if len(freqs) > 1 else fmin
    dof_left = max(len(r) - Q.shape[1] - 2, 1)
    scale = max(1.0, (float(r @ r) - stats.max()) / dof_left)
    tol = chi2.isf(ALIAS_LEVEL, 1) * scale
    padded = np.concatenate([[-np.inf], stats, [-np.inf]])
    peaks = [i for i in range(len(stats)) if padded[i + 1] >= padded[i] and padded[i + 1] >= padded[i + 2]
             and stats[i] >= 0.9 * stats.max() - tol]  # the coarse grid (6 per independent period) misses a top by < 10 %
    peaks = sorted(peaks, key=lambda i: -stats[i])[:MAX_ALIASES]
    refined = []
    for i in peaks:  # refine: the phase needs the period well
        fine = np.linspace(max(freqs[i] - df, fmin), min(freqs[i] + df, fmax), 41)
        fstats, fcoef = stats_at(fine)
        j = int(np.argmax(fstats))
        refined.append((float(fstats[j]), float(fine[j]), fcoef[j]))
    refined.sort(key=lambda t: -t[0])
    aliases = [{"period_deg": 1 / f_, "statistic": st_} for st_, f_, _ in refined if st_ >= refined[0][0] - tol]
    # of periods that fit equally well, name the longest: the one sampled most densely (resolved, when any is)
    stat, fr, (a_s, a_c) = min((t for t in refined if t[0] >= refined[0][0] - tol), key=lambda t: t[1])
    x = 2 * np.pi * fr * theta_deg
    signal = (sens * (a_s * np.sin(x) + a_c * np.cos(x))[:, None]).ravel()  # normalised, before projection
    fitted = signal - Q @ (Q.T @ signal)
    return {"period_deg": float(1 / fr), "statistic": float(stat), "amplitude": float(np.hypot(a_s, a_c)),
            "phase": float(np.arctan2(a_c, a_s)), "n_independent": float(n_indep), "aliases": aliases,
            "size_px": _rms_px(fitted, w), "signal": signal,
            "alias_tolerance": float(tol), "band_deg": [float(pmin), float(pmax)],
            "resolved_from_deg": float(RESOLVED_PERIOD_STEPS * step), "step_deg": float(step),
            "periods_deg": (1 / freqs).tolist(), "scan": stats.tolist()}


def _rms_px(x: np.ndarray, w: np.ndarray) -> float:
    """RMS per coordinate (px) of a normalised 2n vector with weights ``w`` (1/σ per row)."""
    return float(np.sqrt(np.mean((x / w) ** 2)))


def scan_p_value(stat: float, dof: int, n_independent: float) -> float:
    """p of the maximum of a scan over ``n_independent`` periods: 1 − (1 − p₁)^M."""
    p1 = _p(stat, dof)
    return float(-np.expm1(n_independent * np.log1p(-p1))) if p1 < 1 else 1.0


def residual_tests(model: MultiFovModel, p: np.ndarray, obs: Observations, r: np.ndarray, J: np.ndarray,
                   w: np.ndarray, scale: float = 1.0, only: set[str] | None = None) -> list[StructureTest]:
    """The residual-structure tests of issue 5 on normalised residuals ``r`` (2n) of the fit with Jacobian ``J``
    (``only``: just these variables)."""
    uv = model.predict(p, obs)[0]
    Q = projector(J)
    out: list[StructureTest] = []

    def add(name: str, X: np.ndarray, detail: dict | None = None) -> None:
        if only is not None and name not in only:
            return
        Xw = X * w[:, None]
        stat, dof, fitted = explained(r, Xw, Q)
        Xw = Xw / np.maximum(np.linalg.norm(Xw, axis=0), 1e-300)
        # the structure before the fit absorbed part of it: only directions of which ≥ VISIBLE_FRACTION survives
        # the projection (else the absorbed part, up to 1/VISIBLE_FRACTION of the visible one, is a guess)
        b, *_ = np.linalg.lstsq(Xw - Q @ (Q.T @ Xw), fitted, rcond=VISIBLE_FRACTION)
        out.append(StructureTest(name, stat / scale, dof, _p(stat / scale, dof), detail or {}, _rms_px(fitted, w), Xw @ b))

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
        if only is not None and f"{axis}_angle" not in only:
            continue
        scan = period_scan(model, p, obs, r, Q, w, k)
        if scan is None:
            out.append(StructureTest(f"{axis}_angle", 0.0, 0, 1.0, {"note": "too few distinct angles within a FOV"}))
            continue
        stat = scan["statistic"] / scale
        out.append(StructureTest(f"{axis}_angle", stat, 2, scan_p_value(stat, 2, scan["n_independent"]),
                                 {"period_deg": scan["period_deg"], "n_independent": scan["n_independent"],
                                  "aliases_deg": [a["period_deg"] for a in scan["aliases"]],
                                  "periods_deg": scan["periods_deg"], "scan": scan["scan"]},
                                 scan["size_px"], scan["signal"]))
    tl = legendre(obs.t_s, 3)
    add("time", _blocks(obs, _per_fov(obs, tl)), {"basis": "Legendre polynomials 1..3 of time per FOV, u and v"})
    if only is not None and "point_order" not in only:
        return out
    order = np.lexsort((obs.t_s, obs.fov))
    rr = r.reshape(-1, 2)[order]
    same = obs.fov[order][1:] == obs.fov[order][:-1]
    rho = float(np.sum(rr[1:] * rr[:-1] * same[:, None]) / np.sum(rr**2))
    zscore = rho * np.sqrt(2 * same.sum())
    from scipy.stats import norm

    out.append(StructureTest("point_order", zscore**2 / scale, 1, float(2 * norm.sf(abs(zscore) / np.sqrt(scale))),
                             {"lag1_autocorrelation": rho}, abs(rho) * _rms_px(r, w)))
    return out


def radial(unit: np.ndarray, m: np.ndarray) -> np.ndarray:
    """Columns (2n, k): the radial unit vector times each column of m."""
    X = np.zeros((2 * len(unit), m.shape[1]))
    X[0::2] = unit[:, :1] * m
    X[1::2] = unit[:, 1:] * m
    return X
