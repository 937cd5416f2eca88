"""Fisher information of a track for the multi-FOV model (docs/conventions.md §2–5), at the nominal values.

The information of one frame at turntable angles θ is JᵀJ/σ², J (2, P) the model's analytic Jacobian of
the centroid (u, v) px with respect to the parameters (the one model of :mod:`..multifov.model`), σ the
centroid noise per frame and coordinate (px). A point of F frames carries F times that. A swept frame is taken
at its mid-exposure angles (the smear's centroid is unbiased for linear motion); its σ along the smear grows by
:func:`smear_factor` (a real, photon-limited sensor's; the simulated sensor keeps σ whatever the smear). The base fit
frees the star (ξ, η) and every FOV's yaw, pitch, roll, f, x0, y0, q1, q2, p1, p2 (the paper's stage 2).

Predicted σ: of every base parameter, and of the z-x-z angles of every structure matrix M_{S_k}^{S_1} (delta
method on :func:`..multifov.calibration.structure_angles`). Detection of a catalogue effect: fitted beside the
base parameters, its parameters' σ; the significance of an effect at a stated size is the smallest
|size| / σ over its parameters (so ≥ 5 means every parameter of it is seen at ≥ 5σ).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

from metrostand.plugins.multifov.calibration import propagate, structure_angles
from metrostand.plugins.multifov.model import BASE_FOV_NAMES, Effect, MultiFovModel, Observations

INTRINSICS = ("f", "x0", "y0", "q1", "q2", "p1", "p2")  # the parameters the targets name per FOV
# Gaussian σ (px) of the star's spot: a swept frame's smear of L px stretches it to an RMS width √(w² + L²/12) along the
# motion, and a photon-limited centroid's σ grows in proportion (across the motion it stays)
SPOT_SIGMA_PX = 1.0


def base_keys(model: MultiFovModel) -> list[str]:
    """The star and every FOV's base parameters (the paper's stage 2)."""
    return ["star_xi", "star_eta"] + [f"{k}[{f}]" for f in model.geometry.fov_ids for k in BASE_FOV_NAMES]


def unit_jacobian(model: MultiFovModel, p: np.ndarray, obs: Observations) -> np.ndarray:
    """(n, 2, P) Jacobian of the centroids (px) per observation row (one frame each, unweighted)."""
    return model.predict(p, obs, jac=True)[1]


def smear_factor(length_px: np.ndarray) -> np.ndarray:
    """σ along the smear over σ at rest for a smear of ``length_px`` px during the exposure (:data:`SPOT_SIGMA_PX`)."""
    return np.sqrt(1.0 + np.asarray(length_px, float) ** 2 / (12.0 * SPOT_SIGMA_PX ** 2))


def whiten(J: np.ndarray, frames: np.ndarray, sigma_px: float, smear_px: np.ndarray | None = None) -> np.ndarray:
    """Rows (n, 2, ...) of centroid derivatives scaled to unit noise: × √frames/σ, and along each row's smear
    vector ``smear_px`` (n, 2) px (None: at rest) × 1/:func:`smear_factor`."""
    out = np.asarray(J, float) * (np.sqrt(np.asarray(frames, float)) / sigma_px).reshape(-1, *([1] * (J.ndim - 1)))
    if smear_px is None:
        return out
    length = np.linalg.norm(smear_px, axis=1)
    e = smear_px / np.where(length > 0, length, 1.0)[:, None]
    along = np.einsum("ni,ni...->n...", e, out)
    return out + np.einsum("n,ni,n...->ni...", 1.0 / smear_factor(length) - 1.0, e, along)


def information(J: np.ndarray, frames: np.ndarray, sigma_px: float, cols: Sequence[int],
                smear_px: np.ndarray | None = None) -> np.ndarray:
    """Σ_rows frames·JᵀΣ⁻¹J over the columns ``cols`` (k, k); Σ = σ²·I at rest, the smear's (:func:`whiten`) else."""
    Jc = whiten(J[:, :, cols], frames, sigma_px, smear_px).reshape(-1, len(cols))
    return Jc.T @ Jc


@dataclass
class Prediction:
    """Predicted σ per quantity (base parameter keys, structure ``k->1.yaw`` ...), in model units (rad, mm, px)."""

    sigma: dict[str, float]

    def targeted(self) -> dict[str, float]:
        """The quantities the default targets name: intrinsics of every FOV and every structure angle."""
        return {k: v for k, v in self.sigma.items() if k.split("[")[0] in INTRINSICS or "->" in k}


def predict_sigma(model: MultiFovModel, p: np.ndarray, A: np.ndarray, keys: Sequence[str]) -> Prediction:
    """σ of the base parameters ``keys`` and of the structure angles from the information ``A`` over ``keys``
    (``LinAlgError`` if ``A`` is singular to working precision: a variance that comes out ≤ 0 or not finite)."""
    C = np.linalg.inv(A)
    if not np.all(np.isfinite(np.diag(C)) & (np.diag(C) > 0)):
        raise np.linalg.LinAlgError("the information matrix is singular to working precision")
    idx = [model.layout.index[k] for k in keys]
    full = np.zeros((model.layout.size, model.layout.size))
    full[np.ix_(idx, idx)] = C
    out = {k: float(np.sqrt(C[i, i])) for i, k in enumerate(keys)}
    out.update(structure_sigma(model, p, full))
    return Prediction(out)


def structure_sigma(model: MultiFovModel, p: np.ndarray, cov_full: np.ndarray) -> dict[str, float]:
    """σ (rad) of the z-x-z angles of M_{S_k}^{S_1}, k = 2..N, from a full covariance."""
    ids = model.geometry.fov_ids
    li = model.layout.index
    out = {}
    for k in ids[1:]:
        nom = tuple(structure_angles(model, p, k, (0.0, 0.0, 0.0)))
        idx = [li[f"{nm}[{f}]"] for f in (ids[0], k) for nm in ("yaw", "pitch", "roll")]
        s = propagate(lambda q, k=k, nom=nom: structure_angles(model, q, k, nom), p, idx, cov_full)
        out.update({f"{k}->{ids[0]}.{a}": float(v) for a, v in zip(("yaw", "pitch", "roll"), s)})
    return out


def catalogue_effects(factories: Mapping[str, Any]) -> list[Effect]:
    """One instance of every catalogue effect a track must reveal (outliers are no track property): the encoder
    error once per axis at the diagnosis' stated period."""
    from metrostand.plugins.diagnosis.diagnose import STATED_PERIOD_DEG

    out: list[Effect] = []
    for eid in sorted(factories):
        if eid == "outliers":
            continue
        if eid == "encoder_periodic_error":
            out += [factories[eid](axis=a, period_deg=STATED_PERIOD_DEG[a]) for a in ("outer", "middle", "inner")]
        else:
            out.append(factories[eid]())
    return out


def effect_label(effect: Effect) -> str:
    axis = effect.settings.get("axis")
    return f"{effect.id}[{axis}]" if axis else effect.id


def effect_significance(model: MultiFovModel, p: np.ndarray, obs: Observations, frames: np.ndarray, sigma_px: float,
                        effect: Effect, scale: float = 1.0, smear_px: np.ndarray | None = None) -> dict[str, Any]:
    """Fit ``effect`` beside the base parameters on ``obs`` (``frames`` per row): per signature column of the
    effect at ``scale`` times its stated size (:func:`..diagnosis.diagnose.probe`) the size over its σ;
    ``significance`` the smallest (every parameter of the effect is seen at least that many σ from zero)."""
    from metrostand.plugins.diagnosis.diagnose import probe

    ext = MultiFovModel(model.geometry, [effect])
    q = ext.vector()
    for k, i in model.layout.index.items():
        q[ext.layout.index[k]] = p[i]
    cols, values = probe(effect, ext, q, obs)
    n = len(obs)
    J = whiten(unit_jacobian(ext, q, obs)[:, :, [ext.layout.index[k] for k in base_keys(ext)]], frames, sigma_px, smear_px)
    J = J.reshape(2 * n, -1)
    W = whiten(cols.reshape(n, 2, -1), frames, sigma_px, smear_px).reshape(2 * n, -1) * scale
    Q, _ = np.linalg.qr(J)
    W = W - Q @ (Q.T @ W)
    C = np.linalg.pinv(W.T @ W)
    z = 1.0 / np.sqrt(np.clip(np.diag(C), 1e-300, None))
    return {"effect": effect_label(effect), "parameters": {k: float(v * scale) for k, v in values.items()},
            "z": [float(x) for x in z], "significance": float(z.min())}
