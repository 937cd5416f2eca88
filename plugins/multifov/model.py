"""The multi-FOV star sensor measurement model of docs/conventions.md §2–5, with analytic derivatives.

One module for simulation and estimation: the simulated star sensor calls :meth:`MultiFovModel.predict`
to make centroids, the estimator calls it with ``jac=True`` to fit them. Effects of the catalogue
(section 8) plug in as :class:`Effect` subclasses that override stage hooks; the base model never changes
for them.

Chain for one observation (reported turntable angles θ in rad, time t in s):

    angles  θ_true = θ (+ effects)                                   stage hook ``angles``
    axes    a_o, a_m, a_i (nominal chain, + effects)                 stage hook ``axes``
    star    v = normalise(v_ref + ξ e1 + η e2) in T (+ effects)      stage hook ``star``
    table   v_P = R(θ)^T v,  R = Rot(a_o,θ_o) Rot(a_m,θ_m) Rot(a_i,θ_i)
    fov     w = M_P^{S_i} v_P,  M = A_z(roll) A_x(pitch) A_z(yaw)
    focal   f (+ effects)                                            stage hook ``focal``
    pinhole x_r = −f w_1/w_3, y_r = −f w_2/w_3                        (mm)
    lens    g = radial q1, q2 + tangential p1, p2 (+ effects)        stage hook ``distortion``
    image   u = x0 + (x_r + g_x)/s, v = y0 + (y_r + g_y)/s            stage hook ``image`` (may replace)
    measure centroid effects                                          stage hook ``measure``

The star direction is fitted as tangent-plane coordinates (ξ, η) about a reference direction (the
nominal one), which is regular everywhere, also at the zenith where α is singular; α and β are
reported from the fitted vector.

Derivatives are carried forward as *tangents*: every stage value comes with ``d``, its derivative
with respect to the *local* parameter vector of the FOV being evaluated (global parameters first,
then that FOV's own), shape ``value.shape + (L,)``; ``d is None`` means identically zero (this is how
``jac=False`` costs nothing).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from typing import Callable, ClassVar, Iterable, Sequence

import numpy as np

from . import rotations as rz


# --------------------------------------------------------------------------------------------------
# Parameters
# --------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ParamSpec:
    """A model parameter: name, unit (as in docs/conventions.md), default value, typical scale."""

    name: str
    unit: str
    default: float = 0.0
    scale: float = 1.0
    description: str = ""


BASE_FOV_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("yaw", "rad", scale=1e-4, description="FOV azimuth about the sensor's central axis"),
    ParamSpec("pitch", "rad", scale=1e-4, description="boresight tilt"),
    ParamSpec("roll", "rad", scale=1e-4, description="rotation about the boresight"),
    ParamSpec("f", "mm", default=64.4, scale=1e-3, description="focal length"),
    ParamSpec("x0", "px", scale=0.1, description="principal point u"),
    ParamSpec("y0", "px", scale=0.1, description="principal point v"),
    ParamSpec("q1", "mm^-2", scale=1e-7, description="first-order radial distortion"),
    ParamSpec("q2", "mm^-4", scale=1e-9, description="second-order radial distortion"),
    ParamSpec("p1", "mm^-1", scale=1e-6, description="tangential distortion"),
    ParamSpec("p2", "mm^-1", scale=1e-6, description="tangential distortion"),
)
BASE_FOV_NAMES: tuple[str, ...] = tuple(p.name for p in BASE_FOV_PARAMS)
PINHOLE_FOV_NAMES: tuple[str, ...] = ("yaw", "pitch", "roll", "f", "x0", "y0")
DISTORTION_NAMES: tuple[str, ...] = ("q1", "q2", "p1", "p2")
STAR_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("star_xi", "1", scale=1e-4, description="star direction, tangent-plane coordinate along e1"),
    ParamSpec("star_eta", "1", scale=1e-4, description="star direction, tangent-plane coordinate along e2"),
)


@dataclass
class Tangent:
    """A stage value and its derivative with respect to the local parameters (``None``: zero)."""

    value: np.ndarray
    d: np.ndarray | None = None


def t_add(a: np.ndarray | None, b: np.ndarray | None) -> np.ndarray | None:
    """Sum of two tangent derivatives, either of which may be ``None`` (zero)."""
    if a is None:
        return b
    if b is None:
        return a
    return a + b


def t_scale(d: np.ndarray | None, factor: np.ndarray) -> np.ndarray | None:
    """``factor`` (value-shaped) times a tangent derivative; broadcasts over the parameter axis."""
    return None if d is None else d * np.asarray(factor)[..., None]


# --------------------------------------------------------------------------------------------------
# Effects (docs/conventions.md §8): stage hooks
# --------------------------------------------------------------------------------------------------
class Effect:
    """A model extension. Subclasses set ``id``, their parameters, and override any stage hooks.

    Each hook gets the :class:`StageContext` of the FOV group being evaluated and the stage's
    :class:`Tangent`, and returns the modified tangent (value and derivative, with the derivative of
    its own parameters added through ``ctx.param``). Settings that are not fitted (an encoder's axis,
    its period) are constructor arguments.
    """

    id: ClassVar[str] = ""
    global_params: ClassVar[tuple[ParamSpec, ...]] = ()
    fov_params: ClassVar[tuple[ParamSpec, ...]] = ()

    def __init__(self, **settings: object) -> None:
        self.settings = dict(settings)

    def angles(self, ctx: StageContext, theta: Tangent) -> Tangent:  # θ (n, 3) rad
        return theta

    def axes(self, ctx: StageContext, axes: Tangent) -> Tangent:  # rows a_o, a_m, a_i: (3, 3)
        return axes

    def star(self, ctx: StageContext, v: Tangent) -> Tangent:  # (n, 3) unit vectors in T
        return v

    def focal(self, ctx: StageContext, f: Tangent) -> Tangent:  # (n,) mm
        return f

    def distortion(self, ctx: StageContext, xr: Tangent, g: Tangent) -> Tangent:  # (n, 2) mm each; returns g
        return g

    def image(self, ctx: StageContext, xd: Tangent, f: Tangent) -> Tangent | None:
        """Map distorted image-plane coordinates x_d = x_r + g (mm) to pixels; ``None`` keeps the base map."""
        return None

    def measure(self, ctx: StageContext, uv: Tangent) -> Tangent:  # (n, 2) px
        return uv

    def describe(self) -> dict[str, object]:
        return {"id": self.id, "settings": self.settings}


_HOOKS = ("angles", "axes", "star", "focal", "distortion", "image", "measure")


def _overrides(effect: Effect, hook: str) -> bool:
    return getattr(type(effect), hook) is not getattr(Effect, hook)


# --------------------------------------------------------------------------------------------------
# Geometry, observations, layout
# --------------------------------------------------------------------------------------------------
@dataclass
class Geometry:
    """What is known and not fitted: detector, FOV ids, nominal turntable chain, reference star direction."""

    pixel_pitch_mm: float
    image_size_px: tuple[int, int]
    fov_ids: tuple[int, ...]
    axes: np.ndarray = field(default_factory=lambda: np.eye(3))  # rows: a_o (in T), a_m, a_i
    star_ref: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))

    def __post_init__(self) -> None:
        self.axes = np.asarray(self.axes, float) / np.linalg.norm(self.axes, axis=1, keepdims=True)
        self.star_ref = np.asarray(self.star_ref, float) / np.linalg.norm(self.star_ref)
        self.fov_ids = tuple(int(i) for i in self.fov_ids)
        self.e1, self.e2 = rz.tangent_basis(self.star_ref)

    def star_from_tangent(self, xi: float, eta: float) -> np.ndarray:
        n = self.star_ref + xi * self.e1 + eta * self.e2
        return n / np.linalg.norm(n)

    def tangent_from_star(self, v: np.ndarray) -> tuple[float, float]:
        v = np.asarray(v, float)
        c = float(v @ self.star_ref)
        if c <= 0:
            raise ValueError("star direction is more than 90° from the reference direction")
        return float(v @ self.e1) / c, float(v @ self.e2) / c


@dataclass
class Observations:
    """Point observations (frames already averaged, or single frames): one row each.

    ``fov`` FOV ids; ``angles_deg`` reported turntable angles (outer, middle, inner) in degrees; ``t_s``
    time in s from the start of the run; ``uv_px`` measured centroids; ``sigma_px`` the 1σ of each
    centroid coordinate (of the mean when averaged); ``point`` point index within its FOV; ``test``
    True for test points kept out of the fit.
    """

    fov: np.ndarray
    angles_deg: np.ndarray
    t_s: np.ndarray
    uv_px: np.ndarray | None = None
    sigma_px: np.ndarray | None = None
    point: np.ndarray | None = None
    test: np.ndarray | None = None
    t0_fov: dict[int, float] | None = None
    _cache: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        self.fov = np.asarray(self.fov, int)
        self.angles_deg = np.asarray(self.angles_deg, float).reshape(-1, 3)
        self.t_s = np.asarray(self.t_s, float)
        n = len(self.fov)
        if self.point is None:
            self.point = np.arange(n)
        if self.test is None:
            self.test = np.zeros(n, bool)
        self.point = np.asarray(self.point, int)
        self.test = np.asarray(self.test, bool)
        if self.uv_px is not None:
            self.uv_px = np.asarray(self.uv_px, float).reshape(-1, 2)
        if self.sigma_px is not None:
            self.sigma_px = np.broadcast_to(np.asarray(self.sigma_px, float), (n,)).copy()

    def __len__(self) -> int:
        return len(self.fov)

    def subset(self, mask: np.ndarray) -> Observations:
        pick = lambda a: None if a is None else a[mask]  # noqa: E731
        return Observations(self.fov[mask], self.angles_deg[mask], self.t_s[mask], pick(self.uv_px),
                            pick(self.sigma_px), self.point[mask], self.test[mask], self.t0_fov)

    def calibration_points(self) -> Observations:
        """The rows a fit uses: all but the test points (itself when there are none)."""
        return self.subset(~self.test) if self.test.any() else self

    def cached(self, key: object, make: Callable[[], object]) -> object:
        """A value derived from the (unchanging) observations, made once: Observations are not mutated in place."""
        if key not in self._cache:
            self._cache[key] = make()
        return self._cache[key]

    def groups(self) -> list[tuple[int, np.ndarray | slice]]:
        """(FOV id, rows) per FOV in id order; rows a slice when the FOV's rows are contiguous."""
        return self.cached("groups", self._groups)

    def _groups(self) -> list[tuple[int, np.ndarray | slice]]:
        out: list[tuple[int, np.ndarray | slice]] = []
        for fid in np.unique(self.fov):
            idx = np.flatnonzero(self.fov == fid)
            contiguous = idx[-1] - idx[0] + 1 == len(idx)
            out.append((int(fid), slice(int(idx[0]), int(idx[-1]) + 1) if contiguous else idx))
        return out

    def t0(self, fov_id: int, rows: np.ndarray | slice) -> float:
        if self.t0_fov is not None and fov_id in self.t0_fov:
            return float(self.t0_fov[fov_id])
        t = self.t_s[rows]
        return float(t.min()) if len(t) else 0.0


class ParamLayout:
    """Order of the full parameter vector: globals (star, global effect parameters), then per FOV.

    Keys: ``star_xi``, ``star_eta``, ``<effect>.<name>`` for global effect parameters; ``<name>[<fov>]``
    for the base per-FOV parameters and ``<effect>.<name>[<fov>]`` for per-FOV effect parameters.
    """

    def __init__(self, geometry: Geometry, effects: Sequence[Effect] = ()):
        self.fov_ids = geometry.fov_ids
        self.global_specs: list[tuple[str, ParamSpec]] = [(p.name, p) for p in STAR_PARAMS]
        self.fov_specs: list[tuple[str, ParamSpec]] = [(p.name, p) for p in BASE_FOV_PARAMS]
        for eff in effects:
            self.global_specs += [(f"{eff.id}.{p.name}", p) for p in eff.global_params]
            self.fov_specs += [(f"{eff.id}.{p.name}", p) for p in eff.fov_params]
        self.n_global = len(self.global_specs)
        self.n_fov = len(self.fov_specs)
        self.n_local = self.n_global + self.n_fov
        self.keys: list[str] = [k for k, _ in self.global_specs]
        self.specs: list[ParamSpec] = [s for _, s in self.global_specs]
        for fid in self.fov_ids:
            self.keys += [f"{k}[{fid}]" for k, _ in self.fov_specs]
            self.specs += [s for _, s in self.fov_specs]
        self.index = {k: i for i, k in enumerate(self.keys)}
        self.local_index = {k: i for i, (k, _) in enumerate(self.global_specs)}
        self.local_index.update({k: self.n_global + i for i, (k, _) in enumerate(self.fov_specs)})

    @property
    def size(self) -> int:
        return len(self.keys)

    def local_columns(self, fov_id: int) -> np.ndarray:
        """Global indices of the local parameter vector of FOV ``fov_id``."""
        k = self.fov_ids.index(fov_id)
        start = self.n_global + k * self.n_fov
        return np.concatenate([np.arange(self.n_global), np.arange(start, start + self.n_fov)])

    def key(self, name: str, fov_id: int | None = None) -> str:
        return name if fov_id is None else f"{name}[{fov_id}]"

    def scales(self) -> np.ndarray:
        return np.array([s.scale for s in self.specs])


@dataclass
class StageContext:
    """What a stage hook knows about the FOV group being evaluated."""

    layout: ParamLayout
    geometry: Geometry
    fov_id: int
    p_local: np.ndarray
    t_s: np.ndarray
    t0_fov: float
    want_d: bool
    param_d: bool = True  # False: tangents are taken with respect to a stage input, not the parameters
    width: int = 0  # length of the tangent axis (the local parameter count unless param_d is False)

    def __post_init__(self) -> None:
        if not self.width:
            self.width = self.layout.n_local

    @property
    def n(self) -> int:
        return len(self.t_s)

    def param(self, name: str, effect: Effect | None = None) -> Tangent:
        """Value and one-hot derivative of a parameter (an effect's own, or a base name like ``"f"``)."""
        key = f"{effect.id}.{name}" if effect is not None else name
        i = self.layout.local_index[key]
        d = None
        if self.want_d and self.param_d:
            d = np.zeros(self.width)
            d[i] = 1.0
        return Tangent(np.asarray(self.p_local[i]), d)


# --------------------------------------------------------------------------------------------------
# The model
# --------------------------------------------------------------------------------------------------
def angle_basis(angles_deg: np.ndarray) -> np.ndarray:
    """The 27 products (27, n) of (cos θ_k, −sin θ_k, 1) over inner, middle, outer axis (that index order)."""
    theta = np.deg2rad(np.asarray(angles_deg, float)).T
    n = theta.shape[1]
    b = np.ones((3, 3, n))  # axis (outer, middle, inner), (cos θ, −sin θ, 1), point
    b[:, 0] = np.cos(theta)
    b[:, 1] = -np.sin(theta)
    return (b[2][:, None, None] * b[1][None, :, None] * b[0][None, None, :]).reshape(27, n)


@lru_cache(maxsize=64)
def chain_basis(axes: tuple[tuple[float, ...], ...]) -> np.ndarray:
    """(27, 3, 3) matrices with R(θ)ᵀ = Σ_j basis[j] · (product j of (cos θ_k, −sin θ_k, 1)) (:func:`angle_basis`)
    for the axes (rows a_o, a_m, a_i); read-only, shared between models of one geometry."""
    per_axis = [np.stack([np.eye(3) - np.outer(a, a), rz.skew(np.asarray(a)), np.outer(a, a)]) for a in np.asarray(axes)]
    out = np.einsum("aij,bjk,ckl->abcil", per_axis[2], per_axis[1], per_axis[0]).reshape(27, 3, 3)
    out.flags.writeable = False
    return out


class MultiFovModel:
    """Predicts centroids (px) of the star seen by each FOV; optionally their Jacobian. ``closed_form``: without
    effect hooks the base chain runs in closed form (False: the general tangent chain always, to check one
    against the other)."""

    def __init__(self, geometry: Geometry, effects: Iterable[Effect] = (), closed_form: bool = True):
        self.geometry = geometry
        self.closed_form = closed_form
        self.effects: list[Effect] = list(effects)
        self.layout = ParamLayout(geometry, self.effects)
        self._hooks = {h: [e for e in self.effects if _overrides(e, h)] for h in _HOOKS}
        self._chain_basis = chain_basis(tuple(map(tuple, geometry.axes)))

    # -- parameter vectors ------------------------------------------------------------------------
    def vector(self, alpha: float | None = None, beta: float | None = None,
               fovs: dict[int, dict[str, float]] | None = None,
               extras: dict[str, float] | None = None) -> np.ndarray:
        """A full parameter vector from physical values (angles in rad); missing ones take defaults.

        ``fovs[id]`` holds base names (``yaw``, ``f`` ...) and ``<effect>.<name>`` keys; ``extras`` holds
        global effect keys. With ``alpha``/``beta`` omitted the star sits at the reference direction.
        """
        p = np.array([s.default for s in self.layout.specs], float)
        if alpha is not None and beta is not None:
            xi, eta = self.geometry.tangent_from_star(rz.star_vector(alpha, beta))
            p[self.layout.index["star_xi"]], p[self.layout.index["star_eta"]] = xi, eta
        for fid, values in (fovs or {}).items():
            for name, val in values.items():
                p[self.layout.index[f"{name}[{int(fid)}]"]] = val
        for key, val in (extras or {}).items():
            p[self.layout.index[key]] = val
        return p

    def star_direction(self, p: np.ndarray) -> np.ndarray:
        return self.geometry.star_from_tangent(p[self.layout.index["star_xi"]], p[self.layout.index["star_eta"]])

    def fov_values(self, p: np.ndarray, fov_id: int) -> dict[str, float]:
        return {k: float(p[self.layout.index[f"{k}[{fov_id}]"]]) for k, _ in self.layout.fov_specs}

    def fov_rotation(self, p: np.ndarray, fov_id: int) -> np.ndarray:
        """M_P^{S_i} of FOV ``fov_id``."""
        v = self.fov_values(p, fov_id)
        return rz.fov_rotation(v["yaw"], v["pitch"], v["roll"])[0]

    # -- prediction -------------------------------------------------------------------------------
    def predict(self, p: np.ndarray, obs: Observations, jac: bool = False) -> tuple[np.ndarray, np.ndarray | None]:
        """Centroids (n, 2) px and, with ``jac``, the Jacobian (n, 2, P) with respect to ``p``."""
        uv = np.empty((len(obs), 2))
        J = np.zeros((len(obs), 2, self.layout.size)) if jac else None
        for fid, rows, cols, value, d in self.blocks(p, obs, jac):
            uv[rows] = value
            if jac:
                J[np.ix_(np.arange(len(obs))[rows], [0, 1], cols)] = d.transpose(2, 1, 0)
        return uv, J

    _last: tuple | None = None  # (observations, (jac, p bytes), blocks) of the last closed-form evaluation

    def blocks(self, p: np.ndarray, obs: Observations, jac: bool = False
               ) -> list[tuple[int, np.ndarray | slice, np.ndarray, np.ndarray, np.ndarray | None]]:
        """Per FOV: (id, rows of ``obs``, global columns, centroids (n_f, 2), local Jacobian (L, 2, n_f) or None).

        The estimator works on these blocks (each FOV's rows depend only on the globals and its own
        parameters). Without effect hooks the base chain runs in closed form for all FOVs at once
        (:meth:`_base_blocks`; the Jacobians are then views of one array, and a repeated call with the
        same observations and parameters returns the same arrays: treat them as read-only); with
        effects the general tangent chain runs, so that their hooks see every stage.
        """
        if self.closed_form and not any(self._hooks.values()):
            # the last evaluation is kept: a fit's next stage starts where the previous one ended
            key = (jac, np.asarray(p, float).tobytes())
            if self._last is None or self._last[0] is not obs or self._last[1] != key:
                self._last = (obs, key, self._base_blocks(p, obs, jac))
            return self._last[2]
        out = []
        for fid, rows in obs.groups():
            cols = self.layout.local_columns(fid)
            ctx = StageContext(self.layout, self.geometry, fid, p[cols], obs.t_s[rows], obs.t0(fid, rows), jac)
            t = self._predict_group(ctx, obs.angles_deg[rows])
            d = None
            if jac:
                d = np.zeros((self.layout.n_local, 2, len(t.value))) if t.d is None else np.ascontiguousarray(t.d.transpose(2, 1, 0))
            out.append((fid, rows, cols, t.value, d))
        return out

    def _base_setup(self, obs: Observations) -> tuple:
        """What :meth:`_base_blocks` derives from the observations once: groups, their angle products,
        row offsets in FOV order, local columns per FOV and all of them flattened."""
        groups = obs.groups()
        Bs = [angle_basis(obs.angles_deg[rows]) for _, rows in groups]
        off = np.concatenate([[0], np.cumsum([B.shape[1] for B in Bs])]).astype(int)
        cols = [self.layout.local_columns(fid) for fid, _ in groups]
        return groups, Bs, off, cols, np.concatenate(cols)

    def _star_coefficients(self, p: np.ndarray, jac: bool) -> np.ndarray:
        """Coefficients (27, 3, K) of R(θ)ᵀ applied to the star and (with ``jac``) its ξ, η tangents (K = 3, else 1).

        Rot(a, φ) = cos φ (I − aaᵀ) + sin φ [a]× + aaᵀ, so R(θ)ᵀ x = Rot(a_i,−θ_i) Rot(a_m,−θ_m) Rot(a_o,−θ_o) x
        is linear in the 27 products of (cos θ_k, −sin θ_k, 1) over the three axes (:func:`angle_basis`).
        The star is a global parameter: the coefficients are shared by all FOVs.
        """
        g, idx = self.geometry, self.layout.index
        nv = g.star_ref + p[idx["star_xi"]] * g.e1 + p[idx["star_eta"]] * g.e2
        norm = np.sqrt(nv @ nv)
        v = nv / norm
        X = np.column_stack([v, (g.e1 - v * (v @ g.e1)) / norm, (g.e2 - v * (v @ g.e2)) / norm]) if jac else v[:, None]
        return self._chain_basis @ X

    def _base_blocks(self, p: np.ndarray, obs: Observations, jac: bool) -> list:
        """The base chain (no effects) of every FOV in one pass over all rows, closed form.

        Per FOV, w and its tangents (ξ, η, yaw, pitch, roll) are one matrix product of the chain
        coefficients with the cached angle products; the camera stage then runs element-wise once over
        the rows of all FOVs with per-row intrinsics. Returns :meth:`blocks`' list; the centroids and
        Jacobians are views of one (N, 2) and one (L, 2, N) array (the rows in FOV order).
        """
        lay, li = self.layout, self.layout.local_index
        groups, Bs, off, cols, flat = obs.cached(("base_setup", lay.n_global, lay.n_fov, self.geometry.fov_ids),
                                                 lambda: self._base_setup(obs))
        N, K = int(off[-1]), 6 if jac else 1
        P = p[flat].reshape(len(groups), lay.n_local)  # local parameter vectors, one row per FOV
        coef = self._star_coefficients(p, jac)  # (27, 3, 3 or 1)
        rots = rz.fov_rotations(P[:, [li["yaw"], li["pitch"], li["roll"]]])  # (G, 4, 3, 3)
        if jac:  # w, then its tangents ξ, η (through the star) and yaw, pitch, roll (through M_P^{S_i})
            Y = np.matmul(rots[:, :, None], coef[None, None])  # (G, 4, 27, 3, 3)
            F = np.concatenate([Y[:, 0], Y[:, 1:, :, :, 0].transpose(0, 2, 3, 1)], axis=3)
        else:
            F = np.matmul(rots[:, :1], coef[None])  # (G, 27, 3, 1)
        W2 = np.empty((3 * K, N))  # rows: component-major (w1, w2, w3) × (value, then 5 tangents)
        for k, B in enumerate(Bs):
            np.matmul(F[k].reshape(27, 3 * K).T, B, out=W2[:, off[k]:off[k + 1]])
        W = W2.reshape(3, K, N)
        # per-row intrinsics and the combinations the camera stage needs (S = 1/s): one repeat for all
        f_, x0_, y0_, q1_, q2_, p1_, p2_ = P[:, [li[k] for k in ("f", "x0", "y0") + DISTORTION_NAMES]].T
        S = 1.0 / self.geometry.pixel_pitch_mm
        f, x0, y0, q1, q2, a1, a2, b1, b2, c1, c2 = np.repeat(np.stack(
            [f_, x0_, y0_, q1_, q2_, S * p1_, S * p2_, 2 * S * p1_, 2 * S * p2_, 2 * S * q1_, 4 * S * q2_]), np.diff(off), axis=1)
        ratio = W[:2, 0] / W[2, 0]  # (w1/w3, w2/w3)
        xy_r = -f * ratio  # (x_r, y_r) mm
        x, y = xy_r
        sq = xy_r * xy_r
        xx, yy = sq
        xy = x * y
        r2 = xx + yy
        radial1 = 1.0 + r2 * (q1 + q2 * r2)
        tx, ty = 3 * xx + yy, xx + 3 * yy  # tangential shapes
        uv = np.empty((N, 2))
        uv[:, 0] = x0 + S * x * radial1 + a1 * tx + b2 * xy
        uv[:, 1] = y0 + S * y * radial1 + b1 * xy + a2 * ty
        d = None
        if jac:
            base = S * radial1
            drad = c1 + c2 * r2  # (2 q1 + 4 q2 r²) / s
            axy = drad * xy + b1 * y + b2 * x  # (I + ∂g/∂x_r) / s: symmetric 2 × 2 per row
            axx = base + drad * xx + 3 * b1 * x + b2 * y
            ayy = base + drad * yy + b1 * x + 3 * b2 * y
            d = np.empty((lay.n_local, 2, N))
            if lay.n_local > len(BASE_FOV_NAMES) + 2:
                d[len(BASE_FOV_NAMES) + 2:] = 0.0  # parameters of effects without hooks
            # ∂x_r = −f ∂(w1/w3): C[u or v, c] is the coefficient of the tangent of w_c
            fi = -f / W[2, 0]
            C = np.empty((2, 3, N))
            np.multiply(fi, axx, out=C[0, 0])
            np.multiply(fi, axy, out=C[0, 1])
            C[1, 0] = C[0, 1]
            np.multiply(fi, ayy, out=C[1, 1])
            C[:, 2] = -(C[:, 0] * ratio[0] + C[:, 1] * ratio[1])
            i5 = [0, 1, li["yaw"], li["pitch"], li["roll"]]
            if i5 == [0, 1, 2, 3, 4]:
                np.einsum("ckn,vcn->kvn", W[:, 1:], C, out=d[:5])
            else:
                d[i5] = np.einsum("ckn,vcn->kvn", W[:, 1:], C)
            d[li["f"], 0] = -(axx * ratio[0] + axy * ratio[1])
            d[li["f"], 1] = -(axy * ratio[0] + ayy * ratio[1])
            d[li["x0"]] = ((1.0,), (0.0,))
            d[li["y0"]] = ((0.0,), (1.0,))
            r2s = S * r2
            np.multiply(xy_r, r2s, out=d[li["q1"]])
            np.multiply(d[li["q1"]], r2, out=d[li["q2"]])
            np.multiply(tx, S, out=d[li["p1"], 0])
            np.multiply(xy, 2 * S, out=d[li["p1"], 1])
            d[li["p2"], 0] = d[li["p1"], 1]
            np.multiply(ty, S, out=d[li["p2"], 1])
        return [(fid, rows, cols[k], uv[off[k]:off[k + 1]], None if d is None else d[:, :, off[k]:off[k + 1]])
                for k, (fid, rows) in enumerate(groups)]

    def _apply(self, hook: str, ctx: StageContext, *args: Tangent) -> Tangent:
        t = args[-1]
        for eff in self._hooks[hook]:
            t = getattr(eff, hook)(ctx, *args[:-1], t)
        return t

    def star_tangent(self, ctx: StageContext) -> Tangent:
        """Star direction in T for the group, (n, 3), with its tangent."""
        g, n = self.geometry, ctx.n
        xi, eta = ctx.p_local[0], ctx.p_local[1]
        nv = g.star_ref + xi * g.e1 + eta * g.e2
        norm = np.linalg.norm(nv)
        v = nv / norm
        d = None
        if ctx.want_d:
            d = np.zeros((3, ctx.width))
            d[:, 0] = (g.e1 - v * (v @ g.e1)) / norm
            d[:, 1] = (g.e2 - v * (v @ g.e2)) / norm
            d = np.broadcast_to(d, (n, 3, ctx.width))
        return Tangent(np.broadcast_to(v, (n, 3)), d)

    def table_vector(self, ctx: StageContext, angles_deg: np.ndarray) -> Tangent:
        """v_P = R(θ)^T v for the group, with its tangent (stages angles, axes, star, table)."""
        n, L = ctx.n, ctx.width
        theta = self._apply("angles", ctx, Tangent(np.deg2rad(angles_deg)))
        axes = self._apply("axes", ctx, Tangent(self.geometry.axes))
        x = self._apply("star", ctx, self.star_tangent(ctx))
        # R^T v = Rot(a_i, −θ_i) Rot(a_m, −θ_m) Rot(a_o, −θ_o) v
        for k in range(3):
            a = axes.value[k]
            phi = -theta.value[:, k]
            rm = rz.rot(a, phi)
            y = np.einsum("nij,nj->ni", rm, x.value)
            d = None
            if ctx.want_d:
                d = None if x.d is None else rm @ x.d
                if theta.d is not None:
                    dphi = -theta.d[:, k, :]
                    d = t_add(d, np.einsum("nij,nj->ni", rz.rot_dtheta(a, phi), x.value)[:, :, None] * dphi[:, None, :])
                if axes.d is not None:
                    d = t_add(d, rz.rot_daxis_apply(a, phi, x.value) @ axes.d[k])
                if d is None:
                    d = np.zeros((n, 3, L))
            x = Tangent(y, d)
        return x

    def _predict_group(self, ctx: StageContext, angles_deg: np.ndarray) -> Tangent:
        vp = self.table_vector(ctx, angles_deg)
        return self.camera(ctx, self.fov_direction(ctx, vp))

    def fov_direction(self, ctx: StageContext, vp: Tangent) -> Tangent:
        """w = M_P^{S_i} v_P with its tangent."""
        li = self.layout.local_index
        yaw, pitch, roll = (ctx.p_local[li[k]] for k in ("yaw", "pitch", "roll"))
        m, dm = rz.fov_rotation(yaw, pitch, roll)
        w = vp.value @ m.T
        d = None
        if ctx.want_d:
            d = np.zeros((ctx.n, 3, ctx.width)) if vp.d is None else np.einsum("ij,njl->nil", m, vp.d)
            for k, name in enumerate(("yaw", "pitch", "roll")):
                d[:, :, li[name]] += vp.value @ dm[k].T
        return Tangent(w, d)

    def camera(self, ctx: StageContext, w: Tangent) -> Tangent:
        """Section 5 from the direction w in S_i to the measured centroid (px), with its tangent.

        Shared with sky frames (docs/conventions.md §8b): w = A s there.
        """
        li, s = self.layout.local_index, self.geometry.pixel_pitch_mm
        n = ctx.n
        f0 = ctx.param("f")
        f = self._apply("focal", ctx, Tangent(np.full(n, f0.value), None if f0.d is None else np.broadcast_to(f0.d, (n, ctx.width))))
        # pinhole
        w3 = w.value[:, 2:3]
        ratio = w.value[:, :2] / w3  # w_1/w_3, w_2/w_3
        xr_v = -f.value[:, None] * ratio
        xr_d = None
        if ctx.want_d:
            dratio = None if w.d is None else (w.d[:, :2, :] - ratio[:, :, None] * w.d[:, 2:3, :]) / w3[:, :, None]
            xr_d = t_add(t_scale(dratio, -np.repeat(f.value[:, None], 2, 1)),
                         None if f.d is None else -ratio[:, :, None] * f.d[:, None, :])
        xr = Tangent(xr_v, xr_d)
        g = self._apply("distortion", ctx, xr, self.base_distortion(ctx, xr))
        xd = Tangent(xr.value + g.value, t_add(xr.d, g.d))
        uv = None
        for eff in self._hooks["image"]:
            uv = eff.image(ctx, xd, f)
        if uv is None:
            pp = np.array([ctx.p_local[li["x0"]], ctx.p_local[li["y0"]]])
            d = None
            if ctx.want_d:
                d = xd.d / s if xd.d is not None else np.zeros((n, 2, ctx.width))
                if ctx.param_d:
                    d[:, 0, li["x0"]] += 1.0
                    d[:, 1, li["y0"]] += 1.0
            uv = Tangent(pp + xd.value / s, d)
        return self._apply("measure", ctx, uv)

    def base_distortion(self, ctx: StageContext, xr: Tangent) -> Tangent:
        """Radial (q1, q2) and tangential (p1, p2) terms g (mm), with the corrected g_y of section 5."""
        li = self.layout.local_index
        q1, q2, p1, p2 = (ctx.p_local[li[k]] for k in DISTORTION_NAMES)
        x, y = xr.value[:, 0], xr.value[:, 1]
        r2 = x * x + y * y
        radial = q1 * r2 + q2 * r2 * r2
        gx = x * radial + p1 * (3 * x * x + y * y) + 2 * p2 * x * y
        gy = y * radial + 2 * p1 * x * y + p2 * (x * x + 3 * y * y)
        d = None
        if ctx.want_d:
            drad = 2 * q1 + 4 * q2 * r2  # ∂radial/∂x = drad·x, ∂radial/∂y = drad·y
            gxx = radial + drad * x * x + 6 * p1 * x + 2 * p2 * y
            gxy = drad * x * y + 2 * p1 * y + 2 * p2 * x
            gyy = radial + drad * y * y + 2 * p1 * x + 6 * p2 * y
            jac = np.stack([np.stack([gxx, gxy], -1), np.stack([gxy, gyy], -1)], -2)  # ∂g/∂x_r (n, 2, 2)
            d = np.zeros((ctx.n, 2, ctx.width)) if xr.d is None else jac @ xr.d
            if ctx.param_d:
                d[:, :, li["q1"]] += np.stack([x * r2, y * r2], -1)
                d[:, :, li["q2"]] += np.stack([x * r2 * r2, y * r2 * r2], -1)
                d[:, :, li["p1"]] += np.stack([3 * x * x + y * y, 2 * x * y], -1)
                d[:, :, li["p2"]] += np.stack([2 * x * y, x * x + 3 * y * y], -1)
        return Tangent(np.stack([gx, gy], -1), d)

    # -- back-projection (section 6) ---------------------------------------------------------------
    def backproject(self, p: np.ndarray, fov_id: int, uv_px: np.ndarray, t_s: np.ndarray | None = None,
                    t0_s: float | None = None, iterations: int = 8) -> np.ndarray:
        """Unit directions w (n, 3) in S_i whose predicted centroid is ``uv_px``: the camera stage inverted.

        ``t_s`` frame times (s) and ``t0_s`` the FOV's first-frame time (s) of the whole data set, for
        time-dependent camera effects (``focal_drift``); give ``t0_s`` (``Observations.t0(fov, rows)``)
        whenever ``t_s`` is a subset of the data, else the earliest time passed is taken.
        Newton's method on (w_1/w_3, w_2/w_3), with the camera stage's own derivative; converges to
        machine precision in a few steps for any distortion a star sensor has.
        """
        uv_px = np.asarray(uv_px, float).reshape(-1, 2)
        n = len(uv_px)
        t = np.zeros(n) if t_s is None else np.asarray(t_s, float)
        if t0_s is None:
            t0_s = float(t.min()) if n else 0.0
        cols = self.layout.local_columns(fov_id)
        ctx = StageContext(self.layout, self.geometry, fov_id, p[cols], t, float(t0_s), False)
        li, s = self.layout.local_index, self.geometry.pixel_pitch_mm
        f = ctx.p_local[li["f"]]
        pp = np.array([ctx.p_local[li["x0"]], ctx.p_local[li["y0"]]])
        ratio = -(uv_px - pp) * s / f  # pinhole start
        for _ in range(iterations):
            w = np.concatenate([ratio, np.ones((n, 1))], 1)
            pred = self._camera_wrt_ratio(ctx, w)
            step = np.linalg.solve(pred.d, (uv_px - pred.value)[:, :, None])[:, :, 0]
            ratio = ratio + step
            if np.max(np.abs(step)) < 1e-15:
                break
        w = np.concatenate([ratio, np.ones((n, 1))], 1)
        return w / np.linalg.norm(w, axis=1, keepdims=True)

    def _camera_wrt_ratio(self, ctx: StageContext, w: np.ndarray) -> Tangent:
        """Camera stage with the tangent taken with respect to (w_1/w_3, w_2/w_3) at w_3 = 1: (n, 2, 2)."""
        n = len(w)
        d = np.zeros((n, 3, 2))
        d[:, 0, 0] = d[:, 1, 1] = 1.0
        probe = StageContext(ctx.layout, ctx.geometry, ctx.fov_id, ctx.p_local, ctx.t_s, ctx.t0_fov,
                             want_d=True, param_d=False, width=2)
        return self.camera(probe, Tangent(w, d))
