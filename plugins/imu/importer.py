"""Import a hand-held Ferraris session (imucal's layouts) as an ``imu-dataset/1`` data set.

Layouts: a CSV of samples (``acc_x … gyr_z``, optionally ``n_samples``) plus a JSON of section ranges
``{"x_p": {"start": i, "end": j}, …}`` (sample indices, end exclusive as in imucal), or a CSV whose ``part``
column labels each sample's section. Sections ``x_p … z_a`` are statics with that IMU axis up (``p``) or
down (``a``); ``x_rot … z_rot`` one full turn about that axis, whose sign is read from the data (the
integrated gyro), since imucal's own convention (clockwise, −360°) depends on how the session was held.
Samples outside the sections become ``transition`` segments (not used by the fit).

Units ``si``: acc m/s², gyro deg/s (imucal's). ``counts``: raw outputs; the nominal scales are estimated
from the data (acc: half the difference of the up and down means over g; gyro: the integrated turn over
360°), so no data sheet is needed; accelerometer scales below :data:`MIN_ACC_COUNTS` counts per m/s² are refused
(the data are not counts).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from metrostand.errors import UserError, read_json, read_text

from .dataset import MIN_SAMPLES, SENSOR, DatasetError, ImuDataset, locate_bad_cell

STATICS = {f"{a}_{s}": (k, 1.0 if s == "p" else -1.0) for k, a in enumerate("xyz") for s in ("p", "a")}
MIN_ACC_COUNTS = 2.0
"""Fewest accelerometer counts per m/s² an output in counts has (about 20 per g; the coarsest digital
accelerometers, 6 bits over ±1.5 g, give 21 per g): an estimated scale below it on any axis means the data are not
counts (m/s² give 1 per m/s², g 0.10)."""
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
        locate_bad_cell(path, [*SENSOR, "n_samples"])
        raise UserError(f"unreadable CSV ({exc})", file=path, hint="write one line per sample, comma-separated") from None
    missing = [c for c in SENSOR if c not in table.column_names]
    if missing:
        raise UserError(f"missing column(s) {', '.join(missing)}", file=path, line=1,
                        hint=f"a Ferraris session needs {', '.join(SENSOR)}")
    cols = {c: np.asarray(table.column(c).to_numpy(zero_copy_only=False), float) for c in SENSOR}
    for c in SENSOR:
        bad = ~np.isfinite(cols[c])
        if bad.any():
            raise DatasetError("empty or not a number", path, int(np.argmax(bad)) + 2, c,
                               hint="every sample needs six finite outputs: fix or drop the line")
    if "n_samples" in table.column_names:
        cols["n_samples"] = np.asarray(table.column("n_samples").to_numpy(zero_copy_only=False), float)
    part = None
    if "part" in table.column_names:
        part = np.asarray(table.column("part").to_numpy(zero_copy_only=False), dtype=object)
        part = np.array(["" if p is None else str(p) for p in part])
    return cols, part


def _json_at(text: str, key: str) -> tuple[int, int]:
    """Line and column (1-based) of the JSON key ``key`` in ``text`` (its first occurrence; 1, 1 if not found)."""
    import re

    m = re.search(rf'"{re.escape(key)}"\s*:', text)
    if m is None:
        return 1, 1
    return text.count("\n", 0, m.start()) + 1, m.start() - (text.rfind("\n", 0, m.start()) + 1) + 1


def _labels_from_sections(n: int, sections_path: Path) -> np.ndarray:
    """Each sample's section label ('' outside every section) from the JSON of ranges; a range that is not one
    (non-integer ends, reversed, beyond the samples, shorter than imu.md's minimum) or that overlaps another is
    refused at the section's line."""
    hint = "give --sections a JSON object {section: {start, end}, ...}"
    doc, text = read_json(sections_path, hint)
    if not isinstance(doc, dict):
        raise UserError("not a JSON object of sections", file=sections_path, line=1, col=1, hint=hint)

    def refuse(name: str, what: str, hint: str) -> UserError:
        line, col = _json_at(text, name)
        return UserError(f"{name}: {what}", file=sections_path, line=line, col=col, hint=hint)

    labels = np.full(n, "", dtype=object)
    for name, rng in doc.items():
        if name not in STATICS and name not in TURNS:
            raise refuse(name, "unknown section", f"Ferraris sections are {', '.join(list(STATICS) + list(TURNS))}")
        a, b = (rng.get("start"), rng.get("end")) if isinstance(rng, dict) else (None, None)
        if not (type(a) is int and type(b) is int):
            raise refuse(name, f"range {rng!r} is not {{start, end}} in whole sample indices",
                         'write {"start": FIRST, "end": LAST + 1}')
        if b < a:
            raise refuse(name, f"range {a}..{b} is reversed (end before start)", "swap start and end")
        if not 0 <= a <= b <= n:
            raise refuse(name, f"range {a}..{b} outside the {n} samples (0..{n})", "give sample indices of the session CSV")
        if b - a < MIN_SAMPLES:
            raise refuse(name, f"range {a}..{b} has {b - a} sample(s), at least {MIN_SAMPLES} are needed (imu.md §5)",
                         "give the section its full record")
        taken = labels[a:b] != ""
        if taken.any():
            other = labels[a:b][taken][0]
            raise refuse(name, f"range {a}..{b} overlaps section {other!r} ({doc[other]['start']}..{doc[other]['end']})",
                         "give each sample to one section at most")
        labels[a:b] = name
    return labels.astype(str)


def _plausible_counts(acc_scale: np.ndarray, csv: Path) -> None:
    """Refuse ``--units counts`` whose estimated accelerometer scales (counts per m/s², each axis) are below
    :data:`MIN_ACC_COUNTS`: data already in SI units (or in g), whose nominal scales would be about 1 and the fit's
    outputs silently in the wrong units."""
    if np.all(np.abs(acc_scale) >= MIN_ACC_COUNTS):
        return
    shown = ", ".join(f"{v:.3g}" for v in acc_scale)
    raise UserError(f"--units counts: the accelerometer scales estimated from the statics, {shown} counts per m/s² "
                    f"(x, y, z), are implausible for counts (fewer than {MIN_ACC_COUNTS:g} per m/s², docs/imu.md): the "
                    "outputs look like m/s² already", file=csv, hint="import it with --units si (acc m/s², gyro deg/s)")


def import_session(csv: str | Path, *, sample_rate_hz: float, sections: str | Path | None = None,
                   units: str = "si", g_mps2: float = 9.81, name: str | None = None, serial: str = "") -> ImuDataset:
    """The session as a data set (hand-held: no turntable columns; nominal orientations in ``segments``)."""
    csv = Path(csv)
    cols, part = _read_samples(csv)
    n = len(cols["acc_x"])
    if sections is not None:
        labels = _labels_from_sections(n, Path(sections))
    elif part is not None:
        labels = np.where(np.isin(part, list(STATICS) + list(TURNS)), part, "")
        names, first, count = np.unique(labels, return_index=True, return_counts=True)
        short = [(f, c, n) for n, f, c in zip(names, first, count) if n and c < MIN_SAMPLES]
        if short:
            f, c, n = min(short)
            raise DatasetError(f"section {n!r} has {c} sample(s), at least {MIN_SAMPLES} are needed (imu.md §5)", csv,
                               int(f) + 2, "part", hint="give the section its full record")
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
    if units == "counts":
        _plausible_counts(scales[0], csv)
    bias_g = np.mean([y[labels == s, 3:].mean(axis=0) for s in STATICS], axis=0)
    for lab, axis in TURNS.items():
        turn = float(np.sum(y[labels == lab, 3 + axis] - bias_g[axis]) / sample_rate_hz) * gyr_to_rad  # rad or counts·s
        axis_b = [0.0, 0.0, 0.0]
        axis_b[axis] = 1.0
        seg_meta[lab] = {"axis_B": axis_b, "rotation_deg": float(np.sign(turn) * 360.0)}
        if units == "counts":
            scales[1, axis] = abs(turn) / (2 * np.pi)
    sensor = {"name": name or csv.stem, "serial": serial, "sample_rate_hz": float(sample_rate_hz), "units": sensor_units,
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
