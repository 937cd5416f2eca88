"""The multi-FOV plugin's stand section ``nominal: {multifov: ...}`` (nominal.schema.json beside this file).

It holds the ``multifov-dataset/1`` descriptor's ``sensor``, ``turntable``, ``star_simulator`` and
``centroid_sigma_px`` (docs/conventions.md §7). Stand files and run logs written before the
section existed have it as the top-level ``dataset_nominal``; it is read from there too.
"""
from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path
from typing import Any

from metrostand.hooks import NominalSection

KEY = "multifov"
LEGACY_KEY = "dataset_nominal"


@lru_cache(maxsize=1)
def section() -> NominalSection:
    schema = json.loads((Path(__file__).with_name("nominal.schema.json")).read_text(encoding="utf-8"))
    return NominalSection(KEY, schema, LEGACY_KEY)


def of_stand(stand: Any) -> dict[str, Any] | None:
    """The section from a stand file's data (``nominal.multifov``, or the older top-level ``dataset_nominal``)."""
    if not isinstance(stand, dict):
        return None
    return (stand.get("nominal") or {}).get(KEY) or stand.get(LEGACY_KEY)


def fov_entry(nominal: dict[str, Any], fov: int) -> dict[str, Any]:
    """The nominal values of FOV ``fov`` (raises ``LookupError`` naming the ids there are)."""
    fovs = (nominal or {}).get("sensor", {}).get("fovs", [])
    for f in fovs:
        if f["id"] == fov:
            return f
    raise LookupError(f"FOV {fov!r} is not in the stand's nominal.multifov.sensor.fovs (ids: {[f['id'] for f in fovs]})")
