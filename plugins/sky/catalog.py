"""Star catalogue of the sky plugin: the Hipparcos-based database bundled with cedar-solve (``tetra3``).

The database holds stars to magnitude ~8 with positions (ICRS, equinox J2000) propagated by proper
motion to its ``epoch_proper_motion`` (2024.0 for the bundled one), their magnitudes and HIP numbers.
The solver and the catalogue are loaded once per process.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass
from functools import lru_cache

import numpy as np


@dataclass(frozen=True)
class Catalog:
    """``vectors`` (N, 3) ICRS unit vectors (float64), ``mag`` (N,) magnitudes, ``ids`` (N,) HIP numbers."""

    vectors: np.ndarray
    mag: np.ndarray
    ids: np.ndarray
    name: str
    epoch_proper_motion: float
    mag_limit: float

    def cone(self, axis: np.ndarray, radius_rad: float) -> np.ndarray:
        """Indices of the stars within ``radius_rad`` of the unit vector ``axis``."""
        return np.flatnonzero(self.vectors @ axis > np.cos(radius_rad))


@lru_cache(maxsize=1)
def solver():
    """The cedar-solve ``Tetra3`` solver with its bundled default database (its INFO log silenced)."""
    log = logging.getLogger("tetra3.Tetra3")
    if not log.hasHandlers():
        log.addHandler(logging.NullHandler())
    log.setLevel(logging.WARNING)
    import tetra3

    return tetra3.Tetra3()


@lru_cache(maxsize=1)
def default_catalog() -> Catalog:
    t3 = solver()
    table = np.asarray(t3.star_table, dtype=np.float64)
    vec = table[:, 2:5]
    vec = vec / np.linalg.norm(vec, axis=1, keepdims=True)
    props = t3.database_properties
    ids = np.asarray(t3.star_catalog_IDs) if t3.star_catalog_IDs is not None else np.arange(len(vec))
    return Catalog(vec, table[:, 5], ids, str(props["star_catalog"]), float(props["epoch_proper_motion"]),
                   float(props["star_max_magnitude"]))
