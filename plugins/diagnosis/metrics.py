"""Section-6 angular-distance errors (intra- and inter-FOV) of a fitted model on test points.

Measured directions come from back-projecting the centroids with the model (``backproject``) and the
FOV rotation; reference directions from the turntable angles through the model's own table chain
(the fitted star direction, and any fitted angle/axis/star effects), both in the table frame P, where
angles between FOVs equal those through the structure model.
"""
from __future__ import annotations

import numpy as np

from metrostand.plugins.multifov.model import MultiFovModel, Observations, StageContext


def directions(model: MultiFovModel, p: np.ndarray, obs: Observations,
               ref_model: tuple[MultiFovModel, np.ndarray] | None = None) -> tuple[dict[int, np.ndarray], dict[int, np.ndarray]]:
    """Per FOV: measured and reference unit star directions in P, (n_f, 3) each.

    ``ref_model`` (model, p) gives the reference directions instead (the truth of a simulation).
    """
    rm, rp = ref_model or (model, p)
    meas, ref = {}, {}
    for fid in np.unique(obs.fov):
        fid = int(fid)
        rows = np.flatnonzero(obs.fov == fid)
        t = obs.t_s[rows]
        cols = rm.layout.local_columns(fid)
        ctx = StageContext(rm.layout, rm.geometry, fid, rp[cols], t, obs.t0(fid, rows), False)
        ref[fid] = rm.table_vector(ctx, obs.angles_deg[rows]).value
        w = _backproject(model, p, fid, obs.uv_px[rows], t, obs.t0(fid, rows))
        meas[fid] = w @ model.fov_rotation(p, fid)
    return meas, ref


def _backproject(model: MultiFovModel, p: np.ndarray, fid: int, uv: np.ndarray, t: np.ndarray, t0: float) -> np.ndarray:
    """``model.backproject`` with the FOV's t0 of the data set (time-dependent camera effects)."""
    shift = t0 - float(t.min()) if len(t) else 0.0
    if shift == 0.0:
        return model.backproject(p, fid, uv, t)
    # backproject takes t0 as the earliest time passed; a sentinel row at t0 fixes it
    w = model.backproject(p, fid, np.vstack([uv, uv[:1]]), np.concatenate([t, [t0]]))
    return w[:-1]


def _angles(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    cross = np.linalg.norm(np.cross(a[:, None, :], b[None, :, :]), axis=-1)
    return np.arctan2(cross, a @ b.T)


def angular_errors(model: MultiFovModel, p: np.ndarray, obs: Observations,
                   ref_model: tuple[MultiFovModel, np.ndarray] | None = None) -> tuple[dict[str, float], dict[str, float]]:
    """RMS angular-distance errors (rad): intra per FOV id ``"k"``, inter per pair ``"j-k"``."""
    meas, ref = directions(model, p, obs, ref_model)
    ids = sorted(meas)
    intra, inter = {}, {}
    for k, j in enumerate(ids):
        iu = np.triu_indices(len(meas[j]), 1)
        d = (_angles(meas[j], meas[j]) - _angles(ref[j], ref[j]))[iu]
        intra[str(j)] = float(np.sqrt(np.mean(d**2))) if d.size else float("nan")
        for l in ids[k + 1:]:
            d = _angles(meas[j], meas[l]) - _angles(ref[j], ref[l])
            inter[f"{j}-{l}"] = float(np.sqrt(np.mean(d**2))) if d.size else float("nan")
    return intra, inter
