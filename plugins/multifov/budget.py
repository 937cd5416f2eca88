"""The multi-FOV calibration's uncertainty budget (docs/uncertainty.md): a ``BudgetProblem`` of the uncertainty plugin.

Measurands: per FOV f, x0, y0, q1, q2, p1, p2; per structure matrix M_{S_k}^{S_1} its z-x-z angles (rad).
Every Type B input of this plugin perturbs the turntable angles of the points, Δθ (n, 3) rad (outer,
middle, inner), linearly in its draws:

- ``turntable_angle`` (axis): θ_true = θ_reported + x on that axis;
- ``turntable_wobble`` (axis): the platform tilted by x about the two directions perpendicular to that
  axis (two draws); a platform rotation ω (in T) is the angle change Δθ = [s_o s_m s_i]⁻¹ ω, s_k the
  axes' directions in T at the point (dR/dθ_k R⁻¹ = [s_k]×);
- ``star_direction``: the collimated beam's direction off by x about the two directions perpendicular to the
  star (two draws; a star turned by −ω is the platform turned by ω, docs/conventions.md §3).

``varies`` shapes the draws: one per run, a·sin + b·cos of the axis angle (harmonic, two per direction), or
one per point. The angle derivative ∂uv/∂θ is the model's own analytic one (an angle-offset effect through
the tangent chain, :class:`AngleOffsets`); the sensitivity coefficients of the estimate follow from the
final weighted Jacobian of stage 2. A Monte Carlo trial adds the drawn Δθ to the reported angles and fresh
centroid noise (σ of the fit: s·σ_px, s² = χ²/dof) to the centroids and re-runs stage 2 from the estimate
(stage 1 only provides a start; from the estimate the same minimum is found in fewer iterations).
"""
from __future__ import annotations

from typing import Any

import numpy as np

from metrostand.plugins.uncertainty.budget import Measurand
from metrostand.plugins.uncertainty.inputs import TypeBInput, input_error

from .names import BUDGET_QUANTITIES as QUANTITIES
from . import rotations as rz
from .calibration import CalibrationResult, structure_angles
from .estimator import UndeterminedParametersError, calibrate, fit
from .model import Effect, MultiFovModel, Observations, ParamSpec, StageContext, Tangent

AXES = ("outer", "middle", "inner")
MEASURED = ("f", "x0", "y0", "q1", "q2", "p1", "p2")
UNITS = {"f": "mm", "x0": "px", "y0": "px", "q1": "mm^-2", "q2": "mm^-4", "p1": "mm^-1", "p2": "mm^-1"}


class AngleOffsets(Effect):
    """θ_k += d_k on all three axes (rad): its Jacobian columns at d = 0 are ∂uv/∂θ_k of every point."""

    id = "angle_offsets"
    global_params = tuple(ParamSpec(f"d_{a}", "rad", scale=1e-6) for a in AXES)

    def angles(self, ctx: StageContext, theta: Tangent) -> Tangent:
        value = np.array(theta.value, float)
        d = None if theta.d is None else np.array(theta.d, float)
        if ctx.want_d and d is None:
            d = np.zeros(value.shape + (ctx.width,))
        for k, a in enumerate(AXES):
            t = ctx.param(f"d_{a}", self)
            value[:, k] += t.value
            if d is not None and t.d is not None:
                d[:, k] += t.d
        return Tangent(value, d)


def angle_derivatives(model: MultiFovModel, p: np.ndarray, obs: Observations) -> np.ndarray:
    """∂uv/∂θ (n, 2, 3) px/rad of every row of ``obs`` at ``p`` (analytic, through the model's tangent chain)."""
    ext = MultiFovModel(model.geometry, [*model.effects, AngleOffsets()])
    q = np.zeros(ext.layout.size)
    for i, k in enumerate(ext.layout.keys):
        if k in model.layout.index:
            q[i] = p[model.layout.index[k]]
    cols = [ext.layout.index[f"angle_offsets.d_{a}"] for a in AXES]
    _, J = ext.predict(q, obs, jac=True)
    return J[:, :, cols]


def spatial_axes(a: np.ndarray, angles_deg: np.ndarray) -> np.ndarray:
    """(n, 3, 3) columns s_o, s_m, s_i: the directions in T of the axes ``a`` (rows a_o, a_m, a_i) at each point."""
    th = np.deg2rad(angles_deg)
    r_o = rz.rot(a[0], th[:, 0])
    r_om = r_o @ rz.rot(a[1], th[:, 1])
    s = np.stack([np.broadcast_to(a[0], (len(th), 3)), r_o @ a[1], r_om @ a[2]], axis=2)
    return s


def _perpendicular(v: np.ndarray) -> np.ndarray:
    """(n, 3, 2) two unit vectors perpendicular to each row of v (n, 3)."""
    v = v / np.linalg.norm(v, axis=1, keepdims=True)
    ek = np.eye(3)[np.argmin(np.abs(v), axis=1)]
    e1 = np.cross(v, ek)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    return np.stack([e1, np.cross(v, e1)], axis=2)


class AnglePerturbations:
    """The Δθ (n, 3) rad that Type B inputs cause at points with reported angles ``angles_deg`` (n, 3), for the
    turntable chain ``axes`` (rows a_o, a_m, a_i) and the star direction ``star`` (in T)."""

    def __init__(self, axes: np.ndarray, star: np.ndarray, angles_deg: np.ndarray):
        self.angles_deg = np.asarray(angles_deg, float)
        self.n = len(self.angles_deg)
        self.axes_T = spatial_axes(axes, self.angles_deg)
        self.axes_inv = np.linalg.inv(self.axes_T)  # angle change per platform rotation
        self.star = np.asarray(star, float)
        self._cache: dict[TypeBInput, np.ndarray] = {}

    def _directions(self, inp: TypeBInput) -> np.ndarray:
        """(n, 3, c): Δθ per unit draw of each of the input's c directions, at every point."""
        if inp.quantity == "turntable_angle":
            d = np.zeros((self.n, 3, 1))
            d[:, AXES.index(_axis(inp)), 0] = 1.0
            return d
        if inp.quantity == "turntable_wobble":
            omega = _perpendicular(self.axes_T[:, :, AXES.index(_axis(inp))])
        else:  # star_direction
            omega = _perpendicular(np.broadcast_to(self.star, (self.n, 3)).copy())
        return self.axes_inv @ omega

    def shapes(self, inp: TypeBInput) -> np.ndarray:
        """(n, 3, q) Δθ per unit draw for a per-run or harmonic input; (n, 3, c) per point for a per-point one."""
        if inp not in self._cache:
            self._cache[inp] = self._shapes(inp)
        return self._cache[inp]

    def _shapes(self, inp: TypeBInput) -> np.ndarray:
        d = self._directions(inp)
        if inp.varies != "harmonic":
            return d
        th = np.deg2rad(self.angles_deg[:, AXES.index(_axis(inp))])
        x = 2 * np.pi * th / np.deg2rad(inp.period_deg)
        return np.concatenate([d * np.sin(x)[:, None, None], d * np.cos(x)[:, None, None]], axis=2)

    def draw_size(self, inp: TypeBInput) -> tuple[int, ...]:
        q = self.shapes(inp).shape[2]
        return (self.n, q) if inp.varies == "per_point" else (q,)

    def apply(self, draws: dict[TypeBInput, np.ndarray]) -> np.ndarray:
        """Δθ (n, 3) rad of the drawn input values."""
        total = np.zeros((self.n, 3))
        for inp, z in draws.items():
            S = self.shapes(inp)
            total += np.einsum("nkq,nq->nk", S, z) if inp.varies == "per_point" else S @ z
        return total


class MultiFovBudget:
    """The :class:`~metrostand.plugins.uncertainty.budget.BudgetProblem` of a two-stage calibration result."""

    quantities = QUANTITIES
    type_a_includes_per_point = True  # s² = χ²/dof: the residual scatter

    def __init__(self, res: CalibrationResult, describe: dict[str, Any] | None = None, failed_checks: list[str] = (),
                 data_files: list[Any] = ()):
        fit2 = res.stage2
        self.failed_checks, self.data_files = list(failed_checks), list(data_files)
        self.model, self.obs = res.model, res.obs.calibration_points()
        self.p_hat, self.free = fit2.p.copy(), fit2.free.copy()
        self.s2 = fit2.chi2 / fit2.dof
        self.dof = float(fit2.dof)
        w = 1.0 / self.obs.sigma_px if self.obs.sigma_px is not None else np.ones(len(self.obs))
        self.w = w
        self.noise_px = np.sqrt(self.s2) / w  # 1σ of each centroid coordinate as the fit sees it
        lay = self.model.layout
        ids = self.model.geometry.fov_ids
        self.nominal = {k: res.structure_nominal(k) for k in ids[1:]}
        ms = [Measurand(f"{nm}[{fid}]", UNITS[nm], float(self.p_hat[lay.index[f'{nm}[{fid}]']])) for fid in ids for nm in MEASURED]
        for k in ids[1:]:
            ang = structure_angles(self.model, self.p_hat, k, self.nominal[k])
            ms += [Measurand(f"{k}->{ids[0]}.{a}", "rad", float(v)) for a, v in zip(("yaw", "pitch", "roll"), ang)]
        self._measurands = ms
        fidx = np.flatnonzero(self.free)
        G = self._gradient(fidx)
        J = fit2.jac  # (2n, k) weighted
        norm = np.linalg.norm(J, axis=0)  # column scaling: the parameters' units span 12 decades
        Jn = J / norm
        ninv = np.linalg.inv(Jn.T @ Jn) / np.outer(norm, norm)
        self.type_a_u = np.sqrt(np.clip(np.einsum("ij,jk,ik->i", G, ninv * self.s2, G), 0.0, None))
        self.influence = (G @ ninv @ J.T).reshape(len(ms), len(self.obs), 2)  # measurand change per weighted residual
        self.D = angle_derivatives(self.model, self.p_hat, self.obs)
        self.pert = AnglePerturbations(self.model.geometry.axes, self.model.star_direction(self.p_hat), self.obs.angles_deg)
        self._describe = dict(describe or {})

    # -- measurands -------------------------------------------------------------------------------
    @property
    def measurands(self) -> list[Measurand]:
        return self._measurands

    def values(self, p: np.ndarray) -> np.ndarray:
        lay, ids = self.model.layout, self.model.geometry.fov_ids
        out = [p[lay.index[f"{nm}[{fid}]"]] for fid in ids for nm in MEASURED]
        for k in ids[1:]:
            out += list(structure_angles(self.model, p, k, self.nominal[k]))
        return np.array(out, float)

    def _gradient(self, fidx: np.ndarray, h: float = 1e-7) -> np.ndarray:
        """(m, k) ∂measurand/∂(free parameters): one-hot for the parameters, central differences (step h rad,
        the structure angles' truncation error ~h², far below their σ) for the structure angles."""
        lay, ids = self.model.layout, self.model.geometry.fov_ids
        pos = {int(i): j for j, i in enumerate(fidx)}
        G = np.zeros((len(self._measurands), len(fidx)))
        row = 0
        for fid in ids:
            for nm in MEASURED:
                G[row, pos[lay.index[f"{nm}[{fid}]"]]] = 1.0
                row += 1
        for k in ids[1:]:
            for fid in (ids[0], k):
                for nm in ("yaw", "pitch", "roll"):
                    i = lay.index[f"{nm}[{fid}]"]
                    a, b = self.p_hat.copy(), self.p_hat.copy()
                    a[i] += h
                    b[i] -= h
                    G[row:row + 3, pos[i]] = (structure_angles(self.model, a, k, self.nominal[k])
                                              - structure_angles(self.model, b, k, self.nominal[k])) / (2 * h)
            row += 3
        return G

    def type_a(self) -> tuple[np.ndarray, float]:
        return self.type_a_u, self.dof

    # -- Type B inputs as angle perturbations --------------------------------------------------------
    def draw_size(self, inp: TypeBInput) -> tuple[int, ...]:
        return self.pert.draw_size(inp)

    def sensitivities(self, inp: TypeBInput) -> np.ndarray:
        S = self.pert.shapes(inp)
        duv = np.einsum("nrk,nkq->nrq", self.D, S) * self.w[:, None, None]  # weighted centroid change per draw
        if inp.varies == "per_point":
            return np.einsum("mnr,nrq->mnq", self.influence, duv).reshape(len(self._measurands), -1)
        return np.einsum("mnr,nrq->mq", self.influence, duv)

    def perturbation(self, draws: dict[TypeBInput, np.ndarray]) -> np.ndarray:
        """Δθ (n, 3) rad of the drawn input values at the calibration points."""
        return self.pert.apply(draws)

    def trial(self, draws: dict[TypeBInput, np.ndarray], rng: np.random.Generator) -> np.ndarray:
        o = self.obs
        angles = o.angles_deg + np.rad2deg(self.perturbation(draws))
        uv = o.uv_px + self.noise_px[:, None] * rng.standard_normal((len(o), 2))
        pert = Observations(o.fov, angles, o.t_s, uv, o.sigma_px, o.point, o.test, o.t0_fov)
        return self.values(fit(self.model, pert, self.p_hat, self.free).p)

    def describe(self) -> dict[str, Any]:
        return {**self._describe, "points": len(self.obs), "dof": self.dof, "chi2_dof": self.s2,
                "type_a": "stage-2 covariance, s² = χ²/dof (docs/calibration.md)"}


def _axis(inp: TypeBInput) -> str:
    if inp.axis not in AXES:
        raise input_error(inp.where, f"input {inp.id}: {inp.quantity} needs axis (outer, middle or inner)",
                          hint="add axis: outer|middle|inner")
    return inp.axis


def measurand_keys(budget: dict[str, Any]) -> list[str]:
    """The measurands a budget of a two-stage calibration has: :data:`MEASURED` of every FOV of its calibration
    (``analysis.result``), the z-x-z angles of every structure matrix of it."""
    result = (budget.get("analysis") or {}).get("result") or {}
    fovs = (result.get("parameters") or {}).get("fovs") or {}
    return ([f"{nm}[{fid}]" for fid in fovs for nm in MEASURED]
            + [f"{pair}.{a}" for pair in result.get("structure") or {} for a in ("yaw", "pitch", "roll")])


def load(path: str, warn: Any = None, reader: Any = None) -> MultiFovBudget:
    """The budget problem of a data set descriptor or run log (``reader``: the log as read already): its two-stage
    calibration, linearised."""
    from .checks import check, findings
    from .dataset import load_any
    ds = load_any(path, warn, reader)
    try:
        res = calibrate(ds)
    except UndeterminedParametersError as exc:  # a FOV short of points (a truncated log?): the file and the remedy
        raise exc.of(path) from None
    checks = check(res, ds)
    return MultiFovBudget(res, {"dataset": ds.summary(), "analysis": "multifov two-stage calibration",
                                "result": res.to_json_dict(), "residual_map": residual_map(res), "checks": checks},
                          findings(checks), ds.files())


def residual_map(res: CalibrationResult) -> dict[str, Any]:
    """Measured − predicted centroids (px) at their image positions, per FOV (the certificate's residual plot, with
    its caption)."""
    o = res.obs
    d = o.uv_px - res.model.predict(res.p, o)[0]
    groups = {}
    for fid in res.model.geometry.fov_ids:
        sel = o.fov == fid
        groups[f"FOV {fid}"] = {"x": np.round(o.uv_px[sel, 0], 2).tolist(), "y": np.round(o.uv_px[sel, 1], 2).tolist(),
                                "dx": np.round(d[sel, 0], 5).tolist(), "dy": np.round(d[sel, 1], 5).tolist()}
    return {"unit": "px", "groups": groups, "caption": "the calibration's residuals at their image positions (px)"}
