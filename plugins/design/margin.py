"""Edge margin of a designed point: how far from where the nominal values put it the star's spot may be.

A track is designed at the nominal values, but the stand's truth differs from them by what is not known before a
calibration: the star simulator's beam direction relative to the table, the sensor's install on the platform
(M_P^C), each FOV's mounting (M_C^{S_i}), principal point and focal length (docs/conventions.md §2–5). To first
order the spot moves by δuv = J δa, J the one model's analytic Jacobian (:mod:`..multifov.model`) in those
parameters at the nominal values, so its covariance per point is J Σ_a Jᵀ (2 × 2 px²), and a point is kept only if
its nominal spot lies ``k`` of that σ, per image axis, inside the image (never less than :data:`FLOOR_PX`).

The model's FOV angles are the z-x-z angles of the product M_C^{S_i} M_P^C: a mounting error is a change of those
angles, an install error φ a small frame rotation on the platform side, M → M (I − [φ]×), mapped to the angles by
the analytic derivatives of :func:`..multifov.rotations.fov_rotation` (exact in the 3-d tangent space, pitch ≠ 0).
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np

from metrostand.errors import UserError
from metrostand.plugins.multifov import rotations as rz
from metrostand.plugins.multifov.model import MultiFovModel, Observations

from .information import SPOT_SIGMA_PX

# a spot cut by the image edge biases its centroid: keep its ±3 Gaussian widths inside whatever the a-priori σ
FLOOR_PX = 3.0 * SPOT_SIGMA_PX
FOV_KEYS = ("yaw", "pitch", "roll", "f", "x0", "y0")
DISTORTION = ("q1", "q2", "p1", "p2")  # the lens' distortion the effects are tested at (:func:`.tracks.effect_point`)


@dataclass(frozen=True)
class APriori:
    """Half-widths of rectangular a-priori distributions (σ = a/√3, as the stand's Type B inputs, docs/uncertainty.md)
    of what moves a spot, and the ``k`` of the k-σ bound; and the lens' expected distortion (q1, q2, p1, p2). The stand
    file states none; the defaults are the largest deviations from the design values of the paper's two sensors
    (docs/conventions.md §9: Table 1, the simulated sensor, and Table 2, the calibrated prototype of the same design,
    64.4 mm on a 2048 px detector) and the prototype's distortion."""

    star_deg: float = 0.30  # Table 1: the beam at β = 89.7° against the nominal zenith (per tangent axis)
    install_deg: float = 0.17  # Table 1: φ_z = 0.17°, φ_x = 0.16°, φ_y = −0.12° (per axis of M_P^C)
    mount_deg: float = 0.24  # Table 1: FOV 1's yaw 0.24° (per z-x-z angle of M_C^{S_i})
    principal_point_px: float = 30.0  # Table 2: FOV 1 at (994.3, 1001.1) against the detector centre 1024 (per axis)
    focal_mm: float = 0.15  # Table 2: 64.5426 mm against the design's 64.4 mm
    k: float = 3.0
    # the lens' expected distortion where the nominal block states none (mm⁻², mm⁻⁴, mm⁻¹, mm⁻¹): the values the effects
    # are tested at (:func:`.tracks.effect_point`). Table 2's FOV 2, of its two the one with the smaller detector_tilt
    # significance on the bound's pool (34σ against 40σ); at zero distortion no track can reveal a detector tilt
    q1: float = -1.2138e-5
    q2: float = 1.0914e-7
    p1: float = -2.1434e-5
    p2: float = 2.8171e-5

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


DEFAULT = APriori()


def angle_covariance(model: MultiFovModel, p: np.ndarray, fid: int, prior: APriori) -> np.ndarray:
    """Covariance (3, 3) rad² of FOV ``fid``'s (yaw, pitch, roll) from its mounting and the sensor's install."""
    v = model.fov_values(p, fid)
    m, dm = rz.fov_rotation(v["yaw"], v["pitch"], v["roll"])
    d = dm.reshape(3, 9).T  # columns: ∂M/∂(yaw, pitch, roll)
    to_angles = np.linalg.lstsq(d, np.stack([(m @ rz.skew(e)).ravel() for e in np.eye(3)], 1), rcond=None)[0]
    s_install, s_mount = (math.radians(a) / math.sqrt(3.0) for a in (prior.install_deg, prior.mount_deg))
    return s_install ** 2 * to_angles @ to_angles.T + s_mount ** 2 * np.eye(3)


class EdgeMargin:
    """The edge margin of one model at the values ``p`` under ``prior``: each FOV's a-priori covariance of what moves
    its spot is computed once, at its first row, and serves every row asked about after (its inputs do not change)."""

    def __init__(self, model: MultiFovModel, p: np.ndarray, prior: APriori = DEFAULT) -> None:
        self.model, self.p, self.prior = model, p, prior
        self._cov: dict[int, tuple[list[int], np.ndarray]] = {}

    def covariance(self, fid: int) -> tuple[list[int], np.ndarray]:
        """FOV ``fid``'s columns of the star (ξ, η) and of its :data:`FOV_KEYS`, and their a-priori covariance (8, 8)
        (rad², mm², px²)."""
        if fid not in self._cov:
            index, prior = self.model.layout.index, self.prior
            cols = [index[k] for k in ("star_xi", "star_eta")] + [index[f"{k}[{fid}]"] for k in FOV_KEYS]
            cov = np.zeros((len(cols), len(cols)))
            cov[[0, 1], [0, 1]] = (math.radians(prior.star_deg) / math.sqrt(3.0)) ** 2
            cov[2:5, 2:5] = angle_covariance(self.model, self.p, fid, prior)
            cov[5, 5] = (prior.focal_mm / math.sqrt(3.0)) ** 2
            cov[[6, 7], [6, 7]] = (prior.principal_point_px / math.sqrt(3.0)) ** 2
            self._cov[fid] = cols, cov
        return self._cov[fid]

    def spot_sigma(self, obs: Observations, jac: np.ndarray | None = None) -> np.ndarray:
        """A-priori σ (n, 2) px of each row's spot, per image axis (u, v) (``jac``: the model's Jacobian (n, 2, P) at
        ``obs``, if the caller has it)."""
        if jac is None:
            _, jac = self.model.predict(self.p, obs, jac=True)
        out = np.zeros((len(obs), 2))
        for fid in np.unique(obs.fov):
            rows = obs.fov == fid
            cols, cov = self.covariance(int(fid))
            j = jac[rows][:, :, cols]
            out[rows] = np.sqrt(np.einsum("nia,ab,nib->ni", j, cov, j))
        return out

    def px(self, obs: Observations, jac: np.ndarray | None = None) -> np.ndarray:
        """The edge margin (n, 2) px each row's nominal spot needs: ``k`` a-priori σ per axis, at least
        :data:`FLOOR_PX` (``jac`` as :meth:`spot_sigma`)."""
        return np.maximum(self.prior.k * self.spot_sigma(obs, jac), FLOOR_PX)


def summary(model: MultiFovModel, p: np.ndarray, fovs: list[int], points: list[np.ndarray], prior: APriori = DEFAULT
            ) -> dict[str, Any]:
    """The a-priori inputs and, per FOV, the least and largest margin (px, per image axis) over its points (n_f, 3) deg."""
    out: dict[str, Any] = {"a_priori": prior.to_json(), "floor_px": FLOOR_PX, "fovs": {}}
    margin = EdgeMargin(model, p, prior)
    for fid, pts in zip(fovs, points):
        if len(pts):
            m = margin.px(Observations(np.full(len(pts), fid), pts, np.zeros(len(pts))))
            out["fovs"][str(fid)] = {"u_px": [float(m[:, 0].min()), float(m[:, 0].max())],
                                     "v_px": [float(m[:, 1].min()), float(m[:, 1].max())]}
    return out


def given(values: list[tuple[str, float]], base: APriori = DEFAULT) -> APriori:
    """``base`` with the named half-widths (or ``k``, or distortion) replaced: ``--a-priori principal_point_px=5``."""
    known = set(asdict(base))
    for name, value in values:
        if name not in known:
            raise UserError(f"--a-priori {name}: no such input", hint=f"inputs: {', '.join(sorted(known))}")
        if name not in DISTORTION and not value > 0:
            raise UserError(f"--a-priori {name}={value:g}: a half-width (and k) must be > 0",
                            hint="only the distortion q1, q2, p1, p2 may be zero or negative")
    return replace(base, **dict(values))
