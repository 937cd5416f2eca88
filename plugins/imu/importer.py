"""Import a hand-held Ferraris session (imucal's layouts) as an ``imu-dataset/1`` data set.

Layouts: a CSV of samples (``acc_x … gyr_z``, optionally ``n_samples``) plus a JSON of section ranges
``{"x_p": {"start": i, "end": j}, …}`` (sample indices, end exclusive as in imucal), or a CSV whose ``part``
column labels each sample's section. Sections ``x_p … z_a`` are statics with that IMU axis up (``p``) or
down (``a``); ``x_rot … z_rot`` one full turn about that axis, whose sign is read from the data (the
integrated gyro), since imucal's own convention (clockwise, −360°) depends on how the session was held.
Samples outside the sections become ``transition`` segments (not used by the fit).

Units ``si``: acc m/s², gyro deg/s (imucal's). ``counts``: raw outputs; the nominal scales are estimated
from the data (acc: half the difference of the up and down means over g; gyro: the integrated turn over
360°), so no data sheet is needed.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from metrostand.errors import UserError, read_json, read_text

from .dataset import MIN_SAMPLES, SENSOR, ImuDataset

STATICS = {f"{a}_{s}": (k, 1.0 if s == "p" else -1.0) for k, a in enumerate("xyz") for s in ("p", "a")}
TURNS = {f"{a}_rot": k for k, a in enumerate("xyz")}


def _read_samples(path: Path) -> tuple[dict[str, np.ndarray], np.ndarray | None]:
    import pyarrow as pa
    import pyarrow.csv as pcsv

    if not path.is_file():
        raise UserError("no such session file", file=path)
    text = read_text(path, "CSV")  # a binary file is refused as the other commands refuse one, its bytes not echoed
    try:
        table = pcsv.read_csv(pa.py_buffer(text.encode("utf-8")),
                              convert_options=pcsv.ConvertOptions(column_types={"part": pa.string()}))
    except pa.ArrowInvalid as exc:
        raise UserError(f"unreadable CSV ({exc})", file=path) from None
    missing = [c for c in SENSOR if c not in table.column_names]
    if missing:
        raise UserError(f"missing column(s) {', '.join(missing)}", file=path, line=1,
                        hint=f"a Ferraris session needs {', '.join(SENSOR)}")
    cols = {c: np.asarray(table.column(c).to_numpy(zero_copy_only=False), float) for c in SENSOR}
    for c in SENSOR:
        bad = ~np.isfinite(cols[c])
        if bad.any():
            raise UserError(f"{c}: empty or not a number", file=path, line=int(np.argmax(bad)) + 2)
    if "n_samples" in table.column_names:
        cols["n_samples"] = np.asarray(table.column("n_samples").to_numpy(zero_copy_only=False), float)
    part = None
    if "part" in table.column_names:
        part = np.asarray(table.column("part").to_numpy(zero_copy_only=False), dtype=object)
        part = np.array(["" if p is None else str(p) for p in part])
    return cols, part


def _labels_from_sections(n: int, sections_path: Path) -> np.ndarray:
    hint = 'give --sections a JSON object {section: {"start": i, "end": j}, ...} (sample indices, end exclusive)'
    doc = read_json(sections_path, hint)[0]
    if not isinstance(doc, dict):
        raise UserError(f"not a JSON object of sections, got {json.dumps(doc)[:60]}", file=sections_path, hint=hint)
    labels = np.full(n, "", dtype=object)
    for name, rng in doc.items():
        if name not in STATICS and name not in TURNS:
            raise UserError(f"unknown section {name!r}", file=sections_path,
                            hint=f"Ferraris sections are {', '.join(list(STATICS) + list(TURNS))}")
        try:
            a, b = int(rng["start"]), int(rng["end"])
        except (TypeError, KeyError, ValueError, OverflowError):
            raise UserError(f"section {name!r}: expected a range {{\"start\": i, \"end\": j}}, got {json.dumps(rng)[:60]}",
                            file=sections_path, hint=hint) from None
        if not 0 <= a < b <= n:
            raise UserError(f"section {name!r}: range {a}..{b} outside the {n} samples", file=sections_path)
        labels[a:b] = name
    return labels.astype(str)


def import_session(csv: str | Path, *, sample_rate_hz: float, sections: str | Path | None = None,
                   units: str = "si", g_mps2: float = 9.81, name: str | None = None) -> ImuDataset:
    """The session as a data set (hand-held: no turntable columns; nominal orientations in ``segments``)."""
    csv = Path(csv)
    cols, part = _read_samples(csv)
    n = len(cols["acc_x"])
    if sections is not None:
        labels = _labels_from_sections(n, Path(sections))
    elif part is not None:
        labels = np.where(np.isin(part, list(STATICS) + list(TURNS)), part, "")
    else:
        raise UserError("no sections: give --sections RANGES.json or a 'part' column", file=csv)
    missing = [s for s in list(STATICS) + list(TURNS) if not np.any(labels == s)]
    if missing:
        raise UserError(f"section(s) {', '.join(missing)} missing", file=Path(sections) if sections else csv,
                        hint="a Ferraris session has six statics and three turns")
    y = np.column_stack([cols[c] for c in SENSOR])
    t = (cols["n_samples"] if "n_samples" in cols else np.arange(n)) / sample_rate_hz
    # contiguous runs of equal labels; unlabelled runs are transitions
    starts = np.flatnonzero(np.r_[True, labels[1:] != labels[:-1]])
    seg = np.empty(n, dtype=object)
    kind = np.empty(n, dtype=object)
    keep = np.ones(n, bool)
    gap = 0
    for a, b in zip(starts, np.r_[starts[1:], n]):
        lab = labels[a]
        if lab:
            seg[a:b], kind[a:b] = lab, "static" if lab in STATICS else "rotation"
        elif b - a >= MIN_SAMPLES:
            seg[a:b], kind[a:b] = f"transition_{gap:02d}", "transition"
            gap += 1
        else:
            keep[a:b] = False
    seg_meta: dict[str, dict] = {}
    sensor_units = {"acc": "m/s^2", "gyr": "deg/s"} if units == "si" else {"acc": "counts", "gyr": "counts"}
    gyr_to_rad = np.deg2rad(1.0) if units == "si" else 1.0
    scales = np.ones((2, 3))
    for lab, (axis, sign) in STATICS.items():
        up = [0.0, 0.0, 0.0]
        up[axis] = sign
        seg_meta[lab] = {"up_B": up}
        if units == "counts" and sign > 0:
            scales[0, axis] = (y[labels == lab, axis].mean() - y[labels == f"{'xyz'[axis]}_a", axis].mean()) / (2 * g_mps2)
    bias_g = np.mean([y[labels == s, 3:].mean(axis=0) for s in STATICS], axis=0)
    for lab, axis in TURNS.items():
        turn = float(np.sum(y[labels == lab, 3 + axis] - bias_g[axis]) / sample_rate_hz) * gyr_to_rad  # rad or counts·s
        axis_b = [0.0, 0.0, 0.0]
        axis_b[axis] = 1.0
        seg_meta[lab] = {"axis_B": axis_b, "rotation_deg": float(np.sign(turn) * 360.0)}
        if units == "counts":
            scales[1, axis] = abs(turn) / (2 * np.pi)
    sensor = {"name": name or csv.stem, "serial": "", "sample_rate_hz": float(sample_rate_hz), "units": sensor_units,
              "mount_deg": [0.0, 0.0, 0.0]}
    if units == "counts":
        sensor["nominal"] = {"acc_scale": scales[0].tolist(), "gyr_scale": scales[1].tolist(),
                             "source": "estimated from the session (acc: up/down means over 2 g; gyro: turn over 360°)"}
    y_model = y.copy()
    if units == "si":
        y_model[:, 3:] = np.deg2rad(y_model[:, 3:])
    nan3 = np.full((keep.sum(), 3), np.nan)
    return ImuDataset(name or csv.stem, sensor, {"g_mps2": float(g_mps2)}, np.eye(3), t[keep], seg[keep].astype(str),
                      kind[keep].astype(str), nan3, nan3.copy(), y_model[keep], np.full(keep.sum(), "cal"),
                      segments=seg_meta)
