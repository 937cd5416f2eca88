"""Sky frames of a multi-FOV sensor through the project's model (docs/conventions.md §8b), and the fit
of the structure from them: the outfield half of the conventional two-step method.

One frame j is one exposure of all FOVs at one body attitude ``B_j`` (ICRS → P); FOV k sees a star of
direction s (ICRS, apparent) at

    w = M_P^{S_k} · B_j · s ,   then section 5 (:meth:`MultiFovModel.camera`, the camera held fixed)

so ``A = M_P^{S_k} B_j`` is section 8b's frame attitude and the FOVs share B_j. ``B_j = E(a_j) B0_j``
with ``E(a) = A_x(a_x) A_y(a_y) A_z(a_z)`` small corrections to a start attitude (a plate solution);
``M_P^{S_k} = A_z(roll_k) A_x(pitch_k) A_z(yaw_k)`` (section 4) for k ≥ 2, ``M_P^{S_1}`` held fixed
(the gauge: only M_{S_k}^{S_1} = M_P^{S_1} (M_P^{S_k})ᵀ is seen by the sky).

:class:`SkyStructureModel` implements the estimator's model protocol
(:class:`~metrostand.plugins.multifov.estimator.EstimatorModel`: ``layout``, ``geometry.fov_ids``,
``blocks``, ``predict``) with the *frames* as groups, so the project's estimator
(:func:`~metrostand.plugins.multifov.estimator.fit`: LM, covariance, rank check) fits it unchanged.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from metrostand.plugins.multifov import rotations as rz
from metrostand.plugins.multifov.model import MultiFovModel, Observations, ParamSpec, StageContext, Tangent

STRUCTURE_NAMES = ("yaw", "pitch", "roll")
ATTITUDE_NAMES = ("att_x", "att_y", "att_z")
_ANGLE = ParamSpec("angle", "rad", scale=1e-4)


def _dA_y(theta: float) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[-s, 0.0, -c], [0.0, 0.0, 0.0], [c, 0.0, -s]])


def attitude_correction(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """E(a) = A_x(a_x) A_y(a_y) A_z(a_z) and its derivatives (3, 3, 3) with respect to a_x, a_y, a_z."""
    ax, ay, az = rz.A_x(a[0]), rz.A_y(a[1]), rz.A_z(a[2])
    return ax @ ay @ az, np.stack([rz.dA_x(a[0]) @ ay @ az, ax @ _dA_y(a[1]) @ az, ax @ ay @ rz.dA_z(a[2])])


@dataclass
class FrameGroups:
    """The ``geometry`` the estimator sees: its groups (``fov_ids``) are the sky frames."""

    fov_ids: tuple[int, ...]


class SkyLayout:
    """Parameter order: structure angles of FOVs 2..N (globals), then three attitude angles per frame."""

    def __init__(self, fov_ids: tuple[int, ...], frames: int):
        self.free_fovs = fov_ids[1:]
        self.fov_ids = tuple(range(frames))  # the estimator's groups
        self.keys = [f"{nm}[{k}]" for k in self.free_fovs for nm in STRUCTURE_NAMES]
        self.n_global = len(self.keys)
        self.keys += [f"{nm}[frame {j}]" for j in range(frames) for nm in ATTITUDE_NAMES]
        self.specs = [_ANGLE] * len(self.keys)
        self.index = {k: i for i, k in enumerate(self.keys)}
        self.n_local = self.n_global + 3

    @property
    def size(self) -> int:
        return len(self.keys)

    def local_columns(self, frame: int) -> np.ndarray:
        start = self.n_global + 3 * frame
        return np.concatenate([np.arange(self.n_global), np.arange(start, start + 3)])

    def key(self, name: str, group: int | None = None) -> str:
        return name if group is None else f"{name}[{group}]"

    def scales(self) -> np.ndarray:
        return np.array([s.scale for s in self.specs])


class SkyStructureModel:
    """Centroids of catalogue stars in sky frames for one camera (``camera``, ``p_camera``: the project's
    model and a parameter vector holding every FOV's intrinsics), ``m_first`` = M_P^{S_1} held fixed,
    ``start`` (frames, 3, 3) the start attitudes B0_j. Rows: ``frame``, sensor ``fov`` and apparent
    direction ``s`` (ICRS) per star, as returned by :meth:`observations`."""

    def __init__(self, camera: MultiFovModel, p_camera: np.ndarray, m_first: np.ndarray, start: np.ndarray,
                 frame: np.ndarray, fov: np.ndarray, s: np.ndarray):
        self.camera, self.p_camera = camera, np.asarray(p_camera, float)
        self.m_first, self.start = np.asarray(m_first, float), np.asarray(start, float)
        self.frame, self.fov, self.s = np.asarray(frame, int), np.asarray(fov, int), np.asarray(s, float)
        self.fov_ids = camera.geometry.fov_ids
        self.layout = SkyLayout(self.fov_ids, len(self.start))
        self.geometry = FrameGroups(self.layout.fov_ids)

    def observations(self, uv_px: np.ndarray | None = None, sigma_px: float | None = None) -> Observations:
        """The rows as estimator observations: group = frame (sorted), no turntable angles."""
        n = len(self.frame)
        if np.any(np.diff(self.frame) < 0):
            raise ValueError("sky rows must be sorted by frame")
        return Observations(self.frame, np.zeros((n, 3)), np.zeros(n), uv_px, None if sigma_px is None else np.full(n, sigma_px))

    def vector(self, structure: dict[int, tuple[float, float, float]]) -> np.ndarray:
        """Parameters from M_P^{S_k} angles (yaw, pitch, roll) rad of FOVs 2..N; attitudes at their start."""
        p = np.zeros(self.layout.size)
        for k in self.layout.free_fovs:
            for nm, val in zip(STRUCTURE_NAMES, structure[k]):
                p[self.layout.index[f"{nm}[{k}]"]] = val
        return p

    def fov_rotation(self, p: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray | None]:
        """M_P^{S_k} and its derivatives (3, 3, 3) with respect to its three angles (None for FOV 1)."""
        if k == self.fov_ids[0]:
            return self.m_first, None
        return rz.fov_rotation(*(p[self.layout.index[f"{nm}[{k}]"]] for nm in STRUCTURE_NAMES))

    def attitudes(self, p: np.ndarray) -> np.ndarray:
        """B_j (frames, 3, 3), ICRS → P."""
        n_g = self.layout.n_global
        return np.stack([attitude_correction(p[n_g + 3 * j:n_g + 3 * j + 3])[0] @ b for j, b in enumerate(self.start)])

    def blocks(self, p: np.ndarray, obs: Observations, jac: bool = False) -> list:
        """Per frame: (frame, rows, global columns, centroids (n_j, 2), local Jacobian (L, 2, n_j) or None)."""
        if len(obs) != len(self.s):
            raise ValueError(f"observations have {len(obs)} rows, the sky model {len(self.s)}")
        lay, cam = self.layout, self.camera
        n_g, L = lay.n_global, lay.n_local
        out = []
        for j, rows in obs.groups():
            e, de = attitude_correction(p[n_g + 3 * j:n_g + 3 * j + 3])
            b0 = self.start[j]
            s = self.s[rows]
            fov = self.fov[rows]
            value = np.empty((len(s), 2))
            d = np.zeros((L, 2, len(s))) if jac else None
            for k in np.unique(fov):
                sel = fov == k
                x0 = s[sel] @ b0.T
                x = x0 @ e.T
                m, dm = self.fov_rotation(p, int(k))
                w = x @ m.T
                dw = None
                if jac:
                    dw = np.zeros((len(x), 3, L))
                    for i in range(3):
                        dw[:, :, n_g + i] = x0 @ (m @ de[i]).T
                    if dm is not None:
                        c = 3 * lay.free_fovs.index(int(k))
                        for i in range(3):
                            dw[:, :, c + i] = x @ dm[i].T
                ctx = StageContext(cam.layout, cam.geometry, int(k), self.p_camera[cam.layout.local_columns(int(k))],
                                   np.zeros(len(x)), 0.0, want_d=jac, param_d=False, width=L)
                uv = cam.camera(ctx, Tangent(w, dw))
                value[sel] = uv.value
                if jac:
                    d[:, :, sel] = uv.d.transpose(2, 1, 0)
            out.append((j, rows, lay.local_columns(j), value, d))
        return out

    def predict(self, p: np.ndarray, obs: Observations, jac: bool = False) -> tuple[np.ndarray, None]:
        """Centroids (n, 2) px (no dense Jacobian: the estimator works on :meth:`blocks`)."""
        uv = np.empty((len(obs), 2))
        for _, rows, _, value, _ in self.blocks(p, obs):
            uv[rows] = value
        return uv, None

    def structure(self, p: np.ndarray, k: int) -> np.ndarray:
        """M_{S_k}^{S_1} = M_P^{S_1} (M_P^{S_k})ᵀ."""
        return self.m_first @ self.fov_rotation(p, k)[0].T
