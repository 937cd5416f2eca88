"""The result of a calibration: physical parameters with σ, structure matrices, section-6 metrics, JSON.

Units as in docs/conventions.md: angles in rad (Euler angles of structure matrices also in deg where the
key says so), f in mm, principal point in px, q1 mm⁻², q2 mm⁻⁴, p1/p2 mm⁻¹.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from . import rotations as rz
from .metrics import Reference, angular_distance_errors
from .model import BASE_FOV_PARAMS, MultiFovModel, Observations

if TYPE_CHECKING:
    from .estimator import FitResult  # the estimator makes a CalibrationResult of its stages' fits

FORMAT = "multifov-calibration/1"
LINEARITY_TOL = 0.25  # |Δχ²/s² − 1| at ±1σ above which the linearised σ are flagged as unreliable (σ off by ≳ 12 %)


def star_angles_with_jacobian(model: MultiFovModel, p: np.ndarray) -> tuple[float, float, np.ndarray]:
    """(α, β) rad of the fitted star and ∂(α, β)/∂(ξ, η) (2, 2), analytic."""
    g = model.geometry
    xi, eta = p[model.layout.index["star_xi"]], p[model.layout.index["star_eta"]]
    nv = g.star_ref + xi * g.e1 + eta * g.e2
    norm = np.linalg.norm(nv)
    v = nv / norm
    dv = np.column_stack([g.e1 - v * (v @ g.e1), g.e2 - v * (v @ g.e2)]) / norm  # (3, 2)
    rho2 = v[0] ** 2 + v[1] ** 2
    dalpha = np.array([-v[1], v[0], 0.0]) / rho2 if rho2 > 0 else np.full(3, np.inf)
    dbeta = np.array([0.0, 0.0, 1.0]) / np.sqrt(rho2) if rho2 > 0 else np.full(3, np.inf)
    alpha, beta = rz.star_angles(v)
    return alpha, beta, np.vstack([dalpha @ dv, dbeta @ dv])


def structure_angles(model: MultiFovModel, p: np.ndarray, k: int, nominal: tuple[float, float, float]) -> np.ndarray:
    """z-x-z angles (yaw, pitch, roll) rad of M_{S_k}^{S_1}, the branch closest to ``nominal``."""
    first = model.geometry.fov_ids[0]
    m = model.fov_rotation(p, first) @ model.fov_rotation(p, k).T
    return np.array(rz.zxz_angles(m, nominal))


def propagate(fn: Any, p: np.ndarray, idx: list[int], cov_full: np.ndarray | None, h: float = 1e-7) -> np.ndarray | None:
    """σ of fn(p) (a vector) from the covariance over parameter indices ``idx`` (central differences)."""
    if cov_full is None:
        return None
    y0 = fn(p)
    G = np.zeros((len(y0), len(idx)))
    for j, i in enumerate(idx):
        a, b = p.copy(), p.copy()
        a[i] += h
        b[i] -= h
        G[:, j] = (fn(a) - fn(b)) / (2 * h)
    C = cov_full[np.ix_(idx, idx)]
    return np.sqrt(np.clip(np.diag(G @ C @ G.T), 0.0, None))


def table_vectors(model: MultiFovModel, angles_deg: np.ndarray, star: np.ndarray) -> np.ndarray:
    """v_P = R(θ)ᵀ v (n, 3) with the nominal turntable chain of the geometry."""
    x = np.broadcast_to(star, (len(angles_deg), 3)).copy()
    theta = np.deg2rad(angles_deg)
    for k in range(3):
        x = np.einsum("nij,nj->ni", rz.rot(model.geometry.axes[k], -theta[:, k]), x)
    return x


@dataclass
class CalibrationResult:
    """Both stages of :func:`~.estimator.calibrate`, the stage-2 model and the observations."""

    model: MultiFovModel
    obs: Observations
    stage1: FitResult
    stage2: FitResult
    nominal: dict[int, dict[str, float]]
    meta: dict[str, Any] = field(default_factory=dict)
    truth: Reference | None = None  # (model, p) of a simulated data set's hidden truth
    sensor: dict[str, str] | None = None  # the unit calibrated: {name, serial} of its data set (serial "" when unknown)

    @property
    def p(self) -> np.ndarray:
        return self.stage2.p

    def _full_cov(self, crb: bool = False) -> np.ndarray | None:
        fit = self.stage2
        c = fit.crb_cov if crb else fit.cov
        if c is None:
            return None
        full = np.zeros((len(fit.p), len(fit.p)))
        idx = np.flatnonzero(fit.free)
        full[np.ix_(idx, idx)] = c
        return full

    def _nominal_angles(self, fid: int) -> tuple[float, float, float]:
        nom = self.nominal.get(fid, {})
        return nom.get("yaw", 0.0), nom.get("pitch", 0.0), nom.get("roll", 0.0)

    def structure_nominal(self, k: int) -> tuple[float, float, float]:
        """z-x-z angles of the nominal M_{S_k}^{S_1} (the branch the reported angles stay closest to)."""
        first = self.model.geometry.fov_ids[0]
        m = rz.fov_rotation(*self._nominal_angles(first))[0] @ rz.fov_rotation(*self._nominal_angles(k))[0].T
        return rz.zxz_angles(m)

    def star(self) -> dict[str, dict[str, Any]]:
        """α, β (rad) with σ and Cramér–Rao σ from the (ξ, η) covariance."""
        alpha, beta, G = star_angles_with_jacobian(self.model, self.p)
        idx = [self.model.layout.index["star_xi"], self.model.layout.index["star_eta"]]
        out = {}
        for name, val, row in (("alpha", alpha, G[0]), ("beta", beta, G[1])):
            entry: dict[str, Any] = {"value": val, "unit": "rad"}
            for label, crb in (("sigma", False), ("cramer_rao", True)):
                c = self._full_cov(crb)
                entry[label] = None if c is None else float(np.sqrt(row @ c[np.ix_(idx, idx)] @ row))
            out[name] = entry
        return out

    def structure(self) -> dict[str, dict[str, Any]]:
        """M_{S_k}^{S_1} for k = 2..N with z-x-z angles (deg, rad) and their σ (rad), and the σ of its
        small-angle error vector about FOV 1's axes (rad; free of the z-x-z sequence's 1/sin(pitch))."""
        ids = self.model.geometry.fov_ids
        out = {}
        li = self.model.layout.index
        for k in ids[1:]:
            nom = self.structure_nominal(k)
            fn = lambda q, k=k, nom=nom: structure_angles(self.model, q, k, nom)  # noqa: E731
            idx = [li[f"{nm}[{f}]"] for f in (ids[0], k) for nm in ("yaw", "pitch", "roll")]
            m = self.model.fov_rotation(self.p, ids[0]) @ self.model.fov_rotation(self.p, k).T
            ang = fn(self.p)
            entry: dict[str, Any] = {"matrix": m.tolist(), "sequence": "z-x-z: M = A_z(roll) A_x(pitch) A_z(yaw)",
                                     "euler_deg": dict(zip(("yaw", "pitch", "roll"), np.rad2deg(ang).tolist())),
                                     "euler_rad": dict(zip(("yaw", "pitch", "roll"), ang.tolist()))}
            for label, crb in (("euler_sigma_rad", False), ("euler_cramer_rao_rad", True)):
                s = propagate(fn, self.p, idx, self._full_cov(crb))
                entry[label] = None if s is None else dict(zip(("yaw", "pitch", "roll"), s.tolist()))
            # sequence-independent: δ with M(q) ≈ (I + [δ]×) M(p̂), about FOV 1's x, y, z (z: its boresight)
            vec = lambda q, k=k, m=m: rz.rotation_vector(  # noqa: E731
                self.model.fov_rotation(q, ids[0]) @ self.model.fov_rotation(q, k).T @ m.T)
            for label, crb in (("small_angle_sigma_rad", False), ("small_angle_cramer_rao_rad", True)):
                s = propagate(vec, self.p, idx, self._full_cov(crb))
                entry[label] = None if s is None else dict(zip(("x", "y", "z"), s.tolist()))
            out[f"{k}->{ids[0]}"] = entry
        return out

    def metrics(self, test_obs: Observations | None = None, reference: Reference | np.ndarray | None = None) -> dict[str, Any]:
        """Section-6 metrics on ``test_obs`` (default: the test points of the calibration data); ``reference``
        as in :func:`.metrics.angular_distance_errors` (default: the fitted model, section 6 as written)."""
        if test_obs is None:
            test_obs = self.obs.subset(self.obs.test)
        if len(test_obs) == 0:
            return {"intra_fov_rad": {}, "inter_fov_rad": {}, "points": 0}
        return angular_distance_errors(self.model, self.p, test_obs, reference)

    def linearity(self) -> dict[str, Any]:
        """How far the linearised σ can be trusted: the cost at ±1σ along each principal axis of the
        stage-2 covariance, as Δχ²/s² (s² = χ²/dof, the variance factor of the σ). It is exactly 1 for a
        model linear in its parameters; a value a means that the σ along that axis is off by about
        1/√a − 1. ``worst_direction``: the loadings (in σ of each parameter) of the axis that deviates most.
        Costs two evaluations without Jacobian per free parameter."""
        fit = self.stage2
        cal = self.obs.calibration_points()
        w = 1.0 / cal.sigma_px if cal.sigma_px is not None else np.ones(len(cal))
        s2 = fit.chi2 / fit.dof
        idx = np.flatnonzero(fit.free)
        sig = fit.sigma[idx]
        # principal axes of the correlation matrix (the covariance in σ units: its eigenvectors do not
        # depend on the parameters' units, whose scales span 10⁻⁷ mm⁻⁴ to 10³ px)
        ev, V = np.linalg.eigh(fit.cov / np.outer(sig, sig))
        axes = V * np.sqrt(np.clip(ev, 0.0, None))  # columns: ±1σ along each axis, in σ of each parameter
        ratios = np.empty((len(ev), 2))
        for i in range(len(ev)):
            for j, sign in enumerate((1.0, -1.0)):
                q = fit.p.copy()
                q[idx] += sign * sig * axes[:, i]
                r = (cal.uv_px - self.model.predict(q, cal)[0]) * w[:, None]
                ratios[i, j] = (float(np.sum(r * r)) - fit.chi2) / s2
        dev = np.abs(ratios - 1.0).max(axis=1)
        worst = int(np.argmax(dev))
        loading = axes[:, worst]
        top = np.argsort(-np.abs(loading))[:3]
        keys = fit.free_keys
        return {"delta_chi2_at_1sigma": [float(ratios.min()), float(ratios.max())], "max_deviation": float(dev[worst]),
                "reliable": bool(dev[worst] <= LINEARITY_TOL), "tolerance": LINEARITY_TOL,
                "worst_direction": {keys[t]: float(loading[t]) for t in top}}

    def parameters(self) -> dict[str, Any]:
        fit, lay = self.stage2, self.model.layout
        units = {s.name: s.unit for s in BASE_FOV_PARAMS}

        def entry(key: str, unit: str) -> dict[str, Any]:
            i = lay.index[key]
            e: dict[str, Any] = {"value": float(fit.p[i]), "sigma": float(fit.sigma[i]), "unit": unit,
                                 "fitted": bool(fit.free[i])}
            e["cramer_rao"] = None if fit.crb_sigma is None else float(fit.crb_sigma[i])
            return e

        out: dict[str, Any] = dict(self.star())
        out["fovs"] = {str(fid): {nm: entry(f"{nm}[{fid}]", units[nm]) for nm in units} for fid in lay.fov_ids}
        base = {"star_xi", "star_eta"} | {f"{nm}[{fid}]" for nm in units for fid in lay.fov_ids}
        out["extensions"] = {k: entry(k, s.unit) for k, s in zip(lay.keys, lay.specs) if k not in base}
        return out

    def residual_table(self) -> dict[str, Any]:
        """Per point: FOV, point index, role, measured − predicted (px) with the stage-2 model."""
        uv, _ = self.model.predict(self.p, self.obs)
        d = self.obs.uv_px - uv
        return {"fov": self.obs.fov.tolist(), "point": self.obs.point.tolist(),
                "role": np.where(self.obs.test, "test", "cal").tolist(),
                "du_px": d[:, 0].tolist(), "dv_px": d[:, 1].tolist()}

    def to_json_dict(self) -> dict[str, Any]:
        """The ``multifov-calibration/1`` document (schemas/multifov-calibration-1.schema.json)."""
        s1, s2 = self.stage1, self.stage2
        m = self.metrics()
        truth_ref = {}
        if self.truth is not None and m["points"]:
            mt = self.metrics(reference=self.truth)
            truth_ref = {"truth_reference": {"intra_fov_rad": mt["intra_fov_rad"], "inter_fov_rad": mt["inter_fov_rad"]}}
        return {
            "format": FORMAT,
            **({"sensor": self.sensor} if self.sensor is not None else {}),
            "dataset": self.meta,
            "parameters": self.parameters(),
            "structure": self.structure(),
            "metrics": {"residual_rms_px": s2.rms_px, "chi2_dof": s2.chi2_dof, "chi2": s2.chi2, "dof": s2.dof,
                        "chi2_units": "sigma" if self.obs.sigma_px is not None else "px^2",
                        "intra_fov_rad": m["intra_fov_rad"], "inter_fov_rad": m["inter_fov_rad"],
                        "test_points": m["points"], "cal_points": int(np.sum(~self.obs.test)), **truth_ref,
                        "linearity": self.linearity()},
            "solver": {"method": "levenberg-marquardt, analytic Jacobian",
                       "stages": [_stage_json("pinhole", s1), _stage_json("full", s2)],
                       "solve_seconds": s1.seconds + s2.seconds},
            "correlation": {"keys": s2.free_keys, "matrix": np.round(s2.correlation(), 6).tolist()},
            "effects": [e.describe() for e in self.model.effects],
            "residuals": self.residual_table(),
        }


def _stage_json(name: str, f: FitResult) -> dict[str, Any]:
    return {"name": name, "iterations": f.iterations, "nfev": f.nfev, "njev": f.njev, "seconds": f.seconds, "converged": f.converged,
            "message": f.message, "rms_px": f.rms_px, "chi2_dof": f.chi2_dof, "free": f.free_keys}
