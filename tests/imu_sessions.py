"""A noise-free hand-held Ferraris session in imucal's layout (CSV of samples and JSON of section ranges), in SI
units (acc m/s², gyro deg/s) or scaled into counts: ``imu import`` input that needs no shared data."""
from __future__ import annotations

import json
from pathlib import Path

RATE_HZ = 100.0
N = 20  # samples per section (imu.md §5 asks for 10 at least)
G = 9.81


def ferraris_session(folder: Path, acc_counts: float = 1.0, gyr_counts: float = 1.0) -> tuple[Path, Path]:
    """(CSV, sections JSON) of six statics (each axis up, then down) and a turn of +360° about each axis in ``N``
    samples; the outputs times ``acc_counts`` (per m/s²) and ``gyr_counts`` (per deg/s)."""
    rows: list[list[float]] = []
    sections: dict[str, dict[str, int]] = {}
    for k, axis in enumerate("xyz"):
        for side, sign in (("p", 1.0), ("a", -1.0)):
            acc = [0.0, 0.0, 0.0]
            acc[k] = sign * G
            sections[f"{axis}_{side}"] = {"start": len(rows), "end": len(rows) + N}
            rows += [acc + [0.0, 0.0, 0.0]] * N
    for k, axis in enumerate("xyz"):
        gyr = [0.0, 0.0, 0.0]
        gyr[k] = 360.0 * RATE_HZ / N
        sections[f"{axis}_rot"] = {"start": len(rows), "end": len(rows) + N}
        rows += [[0.0, 0.0, G] + gyr] * N
    csv, ranges = folder / "session.csv", folder / "session_sections.json"
    scale = [acc_counts] * 3 + [gyr_counts] * 3
    csv.write_text("acc_x,acc_y,acc_z,gyr_x,gyr_y,gyr_z\n" +
                   "".join(",".join(f"{v * s:.6g}" for v, s in zip(r, scale)) + "\n" for r in rows))
    ranges.write_text(json.dumps(sections, indent=1))
    return csv, ranges
