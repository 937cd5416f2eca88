"""What a sky frame's file name says: ``<ISO time>_Alt<deg>_Azi<deg>_<anything>.<ext>``.

For example ``2019-07-29T204726_Alt40_Azi-135_Try1.tiff``: the time of the exposure (time zone not
stated in the name) and the nominal altitude and azimuth (degrees) of the mount. Any part may be missing.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

_TIME = re.compile(r"(\d{4}-\d{2}-\d{2})T(\d{2}):?(\d{2}):?(\d{2}(?:\.\d+)?)")
_ALT = re.compile(r"Alt(-?\d+(?:\.\d+)?)", re.IGNORECASE)
_AZI = re.compile(r"Azi?(-?\d+(?:\.\d+)?)", re.IGNORECASE)


@dataclass(frozen=True)
class FrameName:
    """``time`` (naive datetime: the name holds no time zone), nominal ``alt_deg``, ``az_deg`` (or None)."""

    time: datetime | None
    alt_deg: float | None
    az_deg: float | None


def parse_frame_name(path: str | Path) -> FrameName:
    stem = Path(path).stem
    t = _TIME.search(stem)
    time = datetime.fromisoformat(f"{t.group(1)}T{t.group(2)}:{t.group(3)}:{t.group(4)}") if t else None
    alt, az = _ALT.search(stem), _AZI.search(stem)
    return FrameName(time, float(alt.group(1)) if alt else None, float(az.group(1)) if az else None)
