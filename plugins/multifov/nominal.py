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


FOV_DEG = (0.5, 90.0)  # a star sensor's plausible field of view across its image's larger side (deg)
PITCH_MM = (0.0005, 0.05)  # plausible detector pixel pitches: 0.5–50 µm


@lru_cache(maxsize=1)
def section() -> NominalSection:
    schema = json.loads((Path(__file__).with_name("nominal.schema.json")).read_text(encoding="utf-8"))
    return NominalSection(KEY, schema, LEGACY_KEY, suspect=implausible)


def implausible(nominal: dict[str, Any]) -> list[tuple[tuple, str]]:
    """Optics the stand's section cannot mean, judged from it alone: a pixel pitch outside :data:`PITCH_MM`, a FOV
    whose field of view 2·atan(n·pitch / 2f) (n: the image's larger side) is outside :data:`FOV_DEG`; ``(path within
    the section, what and its likely cause)`` each."""
    import math

    sensor = nominal.get("sensor") or {}
    pitch, n = float(sensor["pixel_pitch_mm"]), max(sensor["image_size_px"])
    out: list[tuple[tuple, str]] = []
    if not PITCH_MM[0] <= pitch <= PITCH_MM[1]:
        cause = (f"in µm instead of mm? ({pitch:g} µm = {pitch / 1000:g} mm)" if pitch > PITCH_MM[1] else
                 f"in m instead of mm? ({pitch:g} m = {pitch * 1000:g} mm)")
        out.append((("sensor", "pixel_pitch_mm"), f"pixel pitch {pitch:g} mm is outside the {PITCH_MM[0] * 1000:g}–"
                    f"{PITCH_MM[1] * 1000:g} µm of detectors: {cause}"))
    for k, fov in enumerate(sensor.get("fovs") or []):
        width = math.degrees(2 * math.atan(n * pitch / (2 * float(fov["f_mm"]))))
        if not FOV_DEG[0] <= width <= FOV_DEG[1] and not out:
            out.append((("sensor", "fovs", k, "f_mm"), f"FOV {fov['id']}: {n} px of {pitch:g} mm with f {fov['f_mm']:g} mm "
                        f"give a {width:.3g}° field of view (a star sensor's: {FOV_DEG[0]:g}–{FOV_DEG[1]:g}°): f_mm or "
                        "pixel_pitch_mm in other units?"))
    return out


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
