"""Section-6 angular-distance errors (docs/conventions.md §6, paper eqs. 10–11): intra-FOV and inter-FOV, in rad.

Measured directions: each point's centroid back-projected with the fitted model (``backproject``, with
the FOV's t0 of the whole data set) and taken to the table frame P with the FOV's M_P^{S_i}; in P the
angle between points of two FOVs equals the one through the structure model M_{S_k}^{S_1}.

Reference directions: v_P = R(θ)ᵀ v from the reported turntable angles through a model's own table
chain (angle, axis and star stages, so fitted encoder, axis and star effects are included), by default
the fitted model itself with its fitted star direction (section 6 as written), or a given truth.

With the fitted reference the star-direction error and the structure error partly cancel (for two FOVs
whose inner angles differ, the reference angle depends on the star direction to first order): the
inter-FOV error against the truth is 1.3–1.8× the self-referenced one on the paper protocol
(docs/calibration.md). Where the truth is known, report both.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from .model import MultiFovModel, Observations, StageContext

Reference = tuple[MultiFovModel, np.ndarray]


def reference_directions(model: MultiFovModel, p: np.ndarray, obs: Observations) -> dict[int, np.ndarray]:
    """Per FOV: unit star directions v_P (n_f, 3) in P of the rows of ``obs`` through ``model``'s table chain."""
    out = {}
    for fid in np.unique(obs.fov):
        fid = int(fid)
        rows = np.flatnonzero(obs.fov == fid)
        ctx = StageContext(model.layout, model.geometry, fid, p[model.layout.local_columns(fid)], obs.t_s[rows],
                           obs.t0(fid, rows), False)
        out[fid] = model.table_vector(ctx, obs.angles_deg[rows]).value
    return out


def measured_directions(model: MultiFovModel, p: np.ndarray, obs: Observations) -> dict[int, np.ndarray]:
    """Per FOV: back-projected centroids of ``obs`` as unit directions (n_f, 3) in P."""
    out = {}
    for fid in np.unique(obs.fov):
        fid = int(fid)
        rows = np.flatnonzero(obs.fov == fid)
        w = model.backproject(p, fid, obs.uv_px[rows], obs.t_s[rows], obs.t0(fid, rows))
        out[fid] = w @ model.fov_rotation(p, fid)
    return out


PAIR_BLOCK = 2_000_000  # pairs evaluated at once: bounds the memory of the pairwise angles (~50 MB a block)


def _angles(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angles (rad) between every row of a and every row of b, stable for small angles."""
    cross = np.linalg.norm(np.cross(a[:, None, :], b[None, :, :]), axis=-1)
    return np.arctan2(cross, a @ b.T)


def _pair_rms(meas: tuple[np.ndarray, np.ndarray], ref: tuple[np.ndarray, np.ndarray], upper: bool) -> float | None:
    """RMS over point pairs (every row of the first against every row of the second; ``upper``: same set, each pair
    once) of the measured minus the reference angle, in blocks of rows so that memory stays bounded when points are
    many (a swept track: every frame a point). None without a pair."""
    (ma, mb), (ra, rb) = meas, ref
    step = max(1, PAIR_BLOCK // max(len(mb), 1))
    total, count = 0.0, 0
    for s in range(0, len(ma), step):
        d = _angles(ma[s:s + step], mb) - _angles(ra[s:s + step], rb)
        if upper:
            d = d[np.arange(s, s + len(d))[:, None] < np.arange(len(mb))[None, :]]
        total += float(np.sum(d ** 2))
        count += d.size
    return float(np.sqrt(total / count)) if count else None


def angular_distance_errors(model: MultiFovModel, p: np.ndarray, obs: Observations,
                            reference: Reference | np.ndarray | None = None) -> dict[str, Any]:
    """Section 6 on the points of ``obs``: ``intra_fov_rad`` {"k": RMS}, ``inter_fov_rad`` {"j-k": RMS}, ``points``.

    ``reference``: None for the fitted model (the spec's definition); a parameter vector of ``model``
    (e.g. the truth of a simulation); or ``(truth_model, p_true)`` when the truth has other effects.
    FOVs with fewer than two points have no intra-FOV entry.
    """
    ref_model, ref_p = (model, p) if reference is None else (
        (model, np.asarray(reference, float)) if isinstance(reference, np.ndarray) else reference)
    meas = measured_directions(model, p, obs)
    ref = reference_directions(ref_model, ref_p, obs)
    ids = sorted(meas)
    intra, inter = {}, {}
    for a, j in enumerate(ids):
        rms = _pair_rms((meas[j], meas[j]), (ref[j], ref[j]), upper=True)
        if rms is not None:
            intra[str(j)] = rms
        for k in ids[a + 1:]:
            inter[f"{j}-{k}"] = _pair_rms((meas[j], meas[k]), (ref[j], ref[k]), upper=False)
    return {"intra_fov_rad": intra, "inter_fov_rad": inter, "points": int(len(obs))}
