"""The sky extensions of docs/conventions.md §8b, as displacements of the catalogue directions.

Each acts before the attitude, on the catalogue unit vector ``s`` (ICRS) of every matched star:
``s' = normalise(s + θ D(s))`` with one parameter θ and a field ``D`` fixed per frame:

- ``stellar_aberration``: ``D = v/c``, the geocentre's barycentric velocity at the frame's time
  (:mod:`.ephemeris`); θ = ``scale``, 1 is the physical value (section 8b: no parameters; the scale is
  fitted only to test it, and is reported against 1). The diurnal part (≤ 0.32″, site unknown) is left out.
- ``atmospheric_refraction``: ``D = z/(s·z) − s`` with ``z`` the zenith direction (ICRS) in the frame;
  θ = ``R0`` (rad): to first order this lifts the star by ``R0 cot h`` towards the zenith (h its altitude),
  i.e. ``h' = h + R0 cot h``.
- ``proper_motion``: ``D = s(t_frame) − s``, the Hipparcos-2 position (ESA I/311, J1991.25) propagated
  linearly by its proper motion to the frame's epoch, minus the database's own position (propagated by the
  database to its ``epoch_proper_motion``); stars without a HIP-2 entry get ``D = 0``. θ = ``scale``, 1 physical.

Fields are kept per frame name, so a subset of frames (cross-validation) reuses them.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from .catalog import HIP2_EPOCH
from .catalog import hip2_vectors as hip2_directions

ARCSEC = np.pi / 180 / 3600
SKY_EFFECT_IDS = ("atmospheric_refraction", "proper_motion", "stellar_aberration")


@dataclass
class SkyEffect:
    """One sky extension: its fitted parameter (name, unit, stated magnitude) and ``fields[frame] (n, 3)``."""

    id: str
    param: str
    unit: str
    stated: float
    fields: dict[str, np.ndarray]
    settings: dict[str, Any] = field(default_factory=dict)
    reveal: str = ""

    @property
    def key(self) -> str:
        return f"{self.id}.{self.param}"


def apparent(s: np.ndarray, fields: Sequence[np.ndarray], theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``s' = normalise(s + Σ θ_j D_j)`` (n, 3) and ``∂s'/∂θ`` (n, 3, k)."""
    if not len(fields):
        return s, np.zeros(s.shape + (0,))
    D = np.stack(fields, axis=-1)
    m = s + D @ np.asarray(theta, float)
    norm = np.linalg.norm(m, axis=1, keepdims=True)
    sp = m / norm
    dm = D / norm[:, :, None]
    return sp, dm - sp[:, :, None] * np.einsum("ni,nik->nk", sp, dm)[:, None, :]


# -- the three effects ---------------------------------------------------------------------------------
def stellar_aberration(frames: Sequence[Any]) -> SkyEffect:
    """Annual aberration from each frame's time (the name's time, taken as UTC)."""
    from .ephemeris import aberration_beta

    fields, beta = {}, {}
    for f in frames:
        b = aberration_beta(f.frame.time)
        fields[f.name] = np.broadcast_to(b, f.s.shape).copy()
        beta[f.name] = float(np.linalg.norm(b) / ARCSEC)
    return SkyEffect("stellar_aberration", "scale", "1", 1.0, fields,
                     {"v_over_c_arcsec": beta, "time_scale": "frame time taken as UTC"},
                     "frames at several epochs (months apart): the aberration field then changes between frames")


def atmospheric_refraction(frames: Sequence[Any], zenith: dict[str, np.ndarray], settings: dict[str, Any]) -> SkyEffect:
    fields = {}
    for f in frames:
        z = zenith[f.name]
        fields[f.name] = z[None, :] / (f.s @ z)[:, None] - f.s
    return SkyEffect("atmospheric_refraction", "R0", "rad", 60 * ARCSEC, fields, settings,
                     "low-altitude frames and a known site/time (the zenith direction)")


def proper_motion(frames: Sequence[Any], catalogue_epoch: float) -> SkyEffect:
    from .ephemeris import julian_date_tt, julian_year

    fields, shift, found_n, epochs = {}, {}, {}, {}
    for f in frames:
        epoch = epochs[f.name] = julian_year(julian_date_tt(f.frame.time))
        v, found = hip2_directions(np.asarray(f.ids, np.int64), epoch)
        d = np.where(found[:, None], v - f.s, 0.0)
        fields[f.name] = d
        shift[f.name] = float(np.sqrt(np.mean(np.sum(d**2, 1))) / ARCSEC)
        found_n[f.name] = int(found.sum())
    return SkyEffect("proper_motion", "scale", "1", 1.0, fields,
                     {"catalogue_epoch": catalogue_epoch, "frame_epoch": epochs, "hip2_epoch": HIP2_EPOCH,
                      "rms_shift_arcsec": shift, "matched_in_hip2": found_n},
                     "frames decades from the catalogue's epoch")
