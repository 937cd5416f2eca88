"""``imu-dataset/1`` (imu.md section 5): ``dataset.yaml`` plus ``samples.csv``, reader and writer.

:func:`read_dataset` rejects, naming the file, line (the CSV's header is line 1) and column: a missing
column, a CSV with no sample, a non-numeric, NaN or empty sensor value or time, time going backwards, a
segment with fewer than 10 samples, a ``rate`` segment whose commanded rate changes, an unknown ``kind`` or
``role``, and (in ``dataset.yaml``) a segment without turntable angles whose nominal orientation is not listed.

Gyro outputs in deg/s are converted to rad/s on reading (an exact change of unit, not a calibration) and
back on writing; the model then sees outputs in SI or counts only.
"""
from __future__ import annotations

import io
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from metrostand.errors import UserError
from metrostand.plugins.multifov.rotations import fov_rotation

from .names import DATASET_FORMAT as FORMAT
from .model import Rows, hand_rows, segment_means, table_rows

COLUMNS = ("t_s", "segment", "kind", "outer_deg", "middle_deg", "inner_deg", "outer_dps", "middle_dps",
           "inner_dps", "acc_x", "acc_y", "acc_z", "gyr_x", "gyr_y", "gyr_z", "role")
SENSOR = ("acc_x", "acc_y", "acc_z", "gyr_x", "gyr_y", "gyr_z")
TABLE = ("outer_deg", "middle_deg", "inner_deg", "outer_dps", "middle_dps", "inner_dps")
KINDS = ("static", "rate", "rotation", "transition")
ROLES = ("cal", "test")
LABELS = ("segment", "kind", "role")  # the text columns
MIN_SAMPLES = 10  # imu.md section 5
SAMPLES = "samples.csv"  # the samples file beside the descriptor (imu.md section 5)
RATE_MISMATCH = 0.02  # refuse a descriptor's sample rate this far (relative) from the time column's: the median
# sample interval is immune to jitter and gaps, a clock's error is ppm, while a wrong rate is off by a factor
RATE_TOL_DPS = 1e-9  # a rate segment's commanded rate may not change by more (file precision)
RATE_BLOCK_DEG = 15.0  # the fit averages a rate segment over blocks of at most this turn, so that what
# changes with the table's angle (gravity in the IMU, time offset) keeps its phase; averaging stays exact


class DatasetError(UserError):
    """A rejected data set; the CLI prints it as one line (file, line, column, what, what to do)."""

    def __init__(self, what: str, path: str | Path, line: int | None = None, column: str | None = None,
                 hint: str | None = None, col: int | None = None):
        self.path, self.row_line, self.column = str(path), line, column
        super().__init__(f"{column}: {what}" if column else what, file=path, line=line, col=col, hint=hint)


@dataclass
class ImuDataset:
    """An ``imu-dataset/1`` data set in memory; ``y`` (n, 6) acc then gyr in output units (gyro deg/s
    already converted to rad/s); turntable columns NaN when not recorded."""

    name: str
    sensor: dict[str, Any]
    site: dict[str, Any]
    axes: np.ndarray
    t_s: np.ndarray
    segment: np.ndarray
    kind: np.ndarray
    angles_deg: np.ndarray
    rates_dps: np.ndarray
    y: np.ndarray
    role: np.ndarray
    noise: dict[str, float] | None = None
    truth: dict[str, Any] | None = None
    segments: dict[str, dict[str, Any]] = field(default_factory=dict)
    path: Path | None = None
    _cache: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)

    def __len__(self) -> int:
        return len(self.t_s)

    def files(self) -> list[Path]:
        """The files the data set was read from: its descriptor and its samples (none when not read from files)."""
        return [self.path, self.path.parent / SAMPLES] if self.path is not None and self.path.suffix != ".mcap" else []

    # -- units ------------------------------------------------------------------------------------
    @property
    def units(self) -> dict[str, str]:
        """Output units as the model sees them (deg/s already converted)."""
        u = dict(self.sensor.get("units") or {})
        return {"acc": u.get("acc", "m/s^2"), "gyr": "rad/s" if u.get("gyr", "rad/s") == "deg/s" else u["gyr"]}

    @property
    def nominal_scales(self) -> np.ndarray:
        """(2, 3) nominal scale factors (output units per SI unit): 1 unless the outputs are counts."""
        nom = self.sensor.get("nominal") or {}
        out = np.ones((2, 3))
        for t, key in enumerate(("acc_scale", "gyr_scale")):
            if self.units[("acc", "gyr")[t]] == "counts" and key in nom:
                out[t] = np.asarray(nom[key], float)
        return out

    @property
    def sample_rate_hz(self) -> float:
        return float(self.sensor.get("sample_rate_hz") or 1.0 / np.median(np.diff(self.t_s)))

    @property
    def on_table(self) -> bool:
        """Whether the samples carry the turntable's angles (computed once)."""
        if "on_table" not in self._cache:
            self._cache["on_table"] = bool(np.isfinite(self.angles_deg).all())
        return self._cache["on_table"]

    def mount(self) -> np.ndarray:
        return fov_rotation(*np.deg2rad(self.sensor.get("mount_deg") or [0.0, 0.0, 0.0]))[0]

    def codes(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """The sorted distinct labels of ``segment``, ``kind`` or ``role`` and each sample's index into them
        (``np.unique(..., return_inverse=True)``, computed once; the reader has them from the CSV)."""
        key = f"codes_{name}"
        if key not in self._cache:
            self._cache[key] = np.unique(getattr(self, name), return_inverse=True)
        return self._cache[key]

    # -- what the model sees --------------------------------------------------------------------
    def sample_rows(self) -> Rows:
        """One :class:`Rows` row per sample (the simulator's and the outlier screen's view; computed once)."""
        if "sample_rows" not in self._cache:
            rep, run = self.runs()
            arrays = {k: v[run] for k, v in rep.__dict__.items() if isinstance(v, np.ndarray)}
            arrays["n"] = np.ones(len(self))
            self._cache["sample_rows"] = replace(rep, **arrays)
        return self._cache["sample_rows"]

    def runs(self) -> tuple[Rows, np.ndarray]:
        """The model's view once per run of samples that share the table's state, segment, role and averaging
        block (a static segment's cal part is one run), ``n`` = run length; and each sample's run."""
        if "runs" not in self._cache:
            self._cache["runs"] = self._runs()
        return self._cache["runs"]

    def _runs(self) -> tuple[Rows, np.ndarray]:
        static = self.kind == "static"
        moving = (self.kind == "rate") | (self.kind == "rotation")
        test = self.role == "test"
        if not self.on_table:  # hand-held: small data, the turns' second-order terms differ per sample
            return self._hand_rows(static, test), np.arange(len(self))
        use = np.column_stack([static | moving, static | moving])
        th = np.deg2rad(self.angles_deg)
        rates = np.deg2rad(self.rates_dps)
        accel = self._accelerations(rates)
        change = np.ones(len(self), bool)  # where the table's state or the averaging block changes
        change[1:] = False
        for col in (*th.T, *rates.T, *accel.T, self.block_keys()):
            change[1:] |= col[1:] != col[:-1]
        first, run = np.flatnonzero(change), np.cumsum(change) - 1
        rep = table_rows(th[first], rates[first], accel[first], self.axes, self.site, self.mount(),
                         static=static[first], segment=self.segment[first], use=use[first], test=test[first])
        return replace(rep, n=np.bincount(run).astype(float)), run

    def _hand_rows(self, static: np.ndarray, test: np.ndarray) -> Rows:
        g = float(self.site.get("g_mps2", 9.81))
        u_acc, u_gyr = np.zeros((len(self), 3)), np.zeros((len(self), 3))
        for label, info in self.segments.items():
            rows = self.segment == label
            if "up_B" in info:
                up = np.asarray(info["up_B"], float)
                u_acc[rows] = g * up / np.linalg.norm(up)
            if "axis_B" in info:
                axis = np.asarray(info["axis_B"], float)
                u_gyr[rows] = axis / np.linalg.norm(axis) * np.deg2rad(float(info["rotation_deg"])) / (
                    rows.sum() / self.sample_rate_hz)
        use = np.column_stack([static, static | (self.kind == "rotation")])
        turning = self.kind == "rotation"
        uu_gyr = u_gyr**2
        uu_gyr[turning] = (self.y[turning, 3:] / self.nominal_scales[1]) ** 2  # the measured profile, to second order
        return hand_rows(u_acc, u_gyr, static=static, segment=self.segment, use=use, test=test, uu_gyr=uu_gyr)

    def _accelerations(self, rates_rps: np.ndarray) -> np.ndarray:
        """Axis accelerations (rad/s²) by differences of the rates within each segment (0 in rate segments)."""
        acc = np.zeros_like(rates_rps)
        starts = np.flatnonzero(np.r_[True, self.segment[1:] != self.segment[:-1]])
        for a, b in zip(starts, np.r_[starts[1:], len(self)]):
            if b - a > 1 and self.kind[a] == "transition":
                acc[a:b] = np.gradient(rates_rps[a:b], self.t_s[a:b], axis=0)
        return acc

    def block_keys(self) -> np.ndarray:
        """The group of each sample the fit averages over: its segment and role, rate segments cut into blocks
        of at most :data:`RATE_BLOCK_DEG` of turn; integers in order of first appearance (computed once)."""
        if "blocks" not in self._cache:
            turn = np.zeros(len(self))
            if self.on_table:
                rate = np.max(np.abs(self.rates_dps), axis=1)
                dt = np.diff(self.t_s, prepend=self.t_s[0])
                turn = np.cumsum(rate * dt)
            blocks = np.where(self.kind == "rate", np.floor(turn / RATE_BLOCK_DEG), 0).astype(np.int64)
            seg = self.codes("segment")[1]
            role = (self.role == "test").astype(np.int64)
            self._cache["blocks"] = _dense((seg * 2 + role) * (int(blocks.max(initial=0)) + 1) + blocks)
        return self._cache["blocks"]

    def rows(self, keep: np.ndarray | None = None) -> tuple[Rows, np.ndarray]:
        """The fit's rows (block means of the used samples, ``keep`` of them when given) and their mean
        outputs (n, 6). Averaged from the runs, weighted by the samples each contributes: exact."""
        cached = self._cache.get("rows")
        if keep is None and cached is not None and cached[0] is self.y:
            return cached[1]
        rep, run = self.runs()
        used = rep.use.any(axis=1)[run]
        if keep is not None:
            used &= keep
        weight = np.bincount(run[used], minlength=len(rep)).astype(float)
        sel = weight > 0
        block_of_run = np.zeros(len(rep), np.int64)
        block_of_run[run] = self.block_keys()
        key = _dense(block_of_run[sel])
        rows, _ = segment_means(replace(rep if sel.all() else rep.subset(sel), n=weight[sel]), key)
        # the outputs: per block, the mean of its used samples
        block_index = np.full(len(rep), -1)
        block_index[np.flatnonzero(sel)] = key
        k = block_index[run[used]]
        y = self.y[used]
        ym = np.stack([np.bincount(k, y[:, c], minlength=len(rows)) for c in range(6)], axis=1) / rows.n[:, None]
        if keep is None:
            self._cache["rows"] = (self.y, (rows, ym))
        return rows, ym

    def sigma(self) -> tuple[np.ndarray, str]:
        """Per-sample white-noise σ (2,) of acc and gyr in output units, and where it came from."""
        if self.noise and self.noise.get("sigma_acc") and self.noise.get("sigma_gyr"):
            s = np.array([self.noise["sigma_acc"], self.noise["sigma_gyr"]], float)
            return s * self.nominal_scales.mean(axis=1), "descriptor"
        static = (self.kind == "static") & (self.role == "cal")
        keys = _dense(self.block_keys()[static])
        y = self.y[static]
        counts = np.bincount(keys)
        means = np.stack([np.bincount(keys, y[:, c]) for c in range(6)], 1) / counts[:, None]
        resid = y - means[keys]
        dof = max(1, len(y) - len(counts))
        var = np.sum(resid**2, axis=0) / dof
        return np.sqrt([var[:3].mean(), var[3:].mean()]), "static_scatter"

    def summary(self) -> dict[str, Any]:
        labels, first = np.unique(self.segment, return_index=True)
        kinds = self.kind[first]
        return {"samples": len(self), "segments": len(labels),
                **{k: int(np.sum(kinds == k)) for k in KINDS if np.any(kinds == k)}}


def first_samples(codes: np.ndarray, count: int) -> np.ndarray:
    """The index of each code's first sample (codes 0..count−1, each present)."""
    first = np.full(count, len(codes))
    change = np.flatnonzero(np.r_[len(codes) > 0, codes[1:] != codes[:-1]])  # only where a run of equal codes starts
    np.minimum.at(first, codes[change], change)
    return first


def _dense(keys: np.ndarray) -> np.ndarray:
    _, first, inv = np.unique(keys, return_index=True, return_inverse=True)
    rank = np.empty(len(first), np.int64)
    rank[np.argsort(first)] = np.arange(len(first))
    return rank[inv]


# --------------------------------------------------------------------------------------------------
# Reading
# --------------------------------------------------------------------------------------------------
def descriptor_path(path: str | Path) -> Path:
    p = Path(path)
    return p / "dataset.yaml" if p.is_dir() else p


def read_dataset(path: str | Path) -> ImuDataset:
    """Read and check an ``imu-dataset/1`` folder (or its ``dataset.yaml``)."""
    import yaml

    desc = descriptor_path(path)
    if not desc.is_file():
        raise DatasetError("no such data set descriptor", desc, hint="give DIR/dataset.yaml of an imu-dataset/1 folder")
    try:
        doc = yaml.safe_load(desc.read_text(encoding="utf-8")) or {}
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        raise DatasetError(f"not valid YAML ({getattr(exc, 'problem', exc)})", desc,
                           mark.line + 1 if mark else None) from None
    if doc.get("format") != FORMAT:
        raise DatasetError(f"format is {doc.get('format')!r}, expected {FORMAT!r}", desc, column="format")
    _refuse_nonfinite(doc, desc)
    sensor = dict(doc.get("sensor") or {})
    units = dict(sensor.get("units") or {})
    for t, allowed in (("acc", ("m/s^2", "counts")), ("gyr", ("deg/s", "rad/s", "counts"))):
        if units.get(t, allowed[0]) not in allowed:
            raise descriptor_error(f"unit {units[t]!r} (known: {', '.join(allowed)})", desc, ("sensor", "units", t),
                                   f"write one of {', '.join(allowed)} (convert other units before writing the data set)")
        scales = (sensor.get("nominal") or {}).get(f"{t}_scale")
        if units.get(t) == "counts" and not (isinstance(scales, list) and len(scales) == 3):
            raise descriptor_error(f"{t} in counts but no nominal.{t}_scale [..3] (counts per SI unit)", desc,
                                   ("sensor", "units", t), f"give sensor.nominal.{t}_scale from the data sheet "
                                   "(imu.md §3: the nominal scale of raw counts comes from the data set)")
    site = {"g_mps2": 9.81, "up_T": [0.0, 0.0, 1.0], "north_T": [1.0, 0.0, 0.0], **(doc.get("site") or {})}
    axes = (doc.get("turntable") or {}).get("axes")
    ax = np.eye(3) if axes is None else np.array([axes["outer"], axes["middle"], axes["inner"]], float)
    csv = desc.parent / SAMPLES
    cols = _read_csv(csv)
    y = np.column_stack([cols[c] for c in SENSOR])
    if units.get("gyr") == "deg/s":
        y[:, 3:] = np.deg2rad(y[:, 3:])
    ds = ImuDataset(str(doc.get("name") or desc.parent.name), sensor, site, ax, cols["t_s"], cols["segment"],
                    cols["kind"], np.column_stack([cols[c] for c in TABLE[:3]]),
                    np.column_stack([cols[c] for c in TABLE[3:]]), y, cols["role"], doc.get("noise"),
                    doc.get("truth"), {str(k): dict(v) for k, v in (doc.get("segments") or {}).items()}, desc)
    ds._cache.update({k: v for k, v in cols.items() if k.startswith("codes_")})
    _check_segments(ds, csv, desc)
    _check_sample_rate(ds, desc)
    return ds


def descriptor_error(what: str, desc: Path, key: tuple[str, ...], hint: str) -> DatasetError:
    """A :class:`DatasetError` at ``key`` (a path of keys) of the descriptor, with its line and column."""
    from metrostand.validation import load_yaml_text

    line, col = load_yaml_text(desc.read_text(encoding="utf-8"), str(desc))[1].at(key)
    return DatasetError(what, desc, line, ".".join(key), hint, col)


def _check_sample_rate(ds: ImuDataset, desc: Path) -> None:
    """Refuse a descriptor ``sample_rate_hz`` that the time column contradicts (beyond :data:`RATE_MISMATCH`)."""
    stated = ds.sensor.get("sample_rate_hz")
    steps = np.diff(ds.t_s)
    steps = steps[steps > 0]
    if not stated or not len(steps):
        return
    seen = 1.0 / float(np.median(steps))
    if abs(seen / float(stated) - 1.0) > RATE_MISMATCH:
        raise descriptor_error(f"{float(stated):g} Hz, but the samples' t_s step by {1 / seen:.6g} s ({seen:.6g} Hz)", desc,
                               ("sensor", "sample_rate_hz"), f"state the rate the samples were taken at (more than "
                               f"{RATE_MISMATCH:.0%} apart), or fix samples.csv's t_s")


def _refuse_nonfinite(doc: Any, desc: Path) -> None:
    """Refuse a descriptor with a number that is not finite (``sample_rate_hz: .nan``), located in it."""
    from metrostand.validation import Marks, ValidationFailed, load_yaml_text, nonfinite_issues

    if nonfinite_issues(doc, Marks(str(desc))):  # rare: only then parse again for the lines and columns
        raise ValidationFailed(nonfinite_issues(doc, load_yaml_text(desc.read_text(encoding="utf-8"), str(desc))[1]))


def _read_csv(csv: Path) -> dict[str, np.ndarray]:
    """The columns: numbers as float64 (NaN where empty), labels as str (and, under ``codes_<name>``, their
    sorted distinct labels and each row's index into them); the first bad cell is located and named."""
    import pyarrow as pa
    import pyarrow.csv as pcsv

    if not csv.is_file():
        raise DatasetError("missing samples.csv beside the descriptor", csv)
    with csv.open("rb") as fh:
        names = [n.strip().strip('"') for n in fh.readline().decode("utf-8", "replace").strip().split(",")]
    missing = [c for c in COLUMNS if c not in names]
    if missing:
        raise DatasetError(f"missing column(s) {', '.join(missing)}", csv, 1, missing[0],
                           hint=f"the header must name {', '.join(COLUMNS)}")
    types = {c: (pa.dictionary(pa.int32(), pa.string()) if c in LABELS else pa.float64()) for c in COLUMNS}
    try:
        table = pcsv.read_csv(csv, convert_options=pcsv.ConvertOptions(column_types=types, null_values=[""],
                                                                        strings_can_be_null=False))
    except pa.ArrowInvalid as exc:
        locate_bad_cell(csv, [c for c in COLUMNS if c not in LABELS])
        raise DatasetError(f"unreadable CSV ({exc})", csv, hint="write one line per sample, comma-separated") from None
    if table.num_rows == 0:
        raise DatasetError("no samples after the header", csv, 2, "t_s", hint="one line per sample")
    out: dict[str, Any] = {}
    for c in COLUMNS:
        if c in LABELS:
            labels, codes = _labels(table.column(c))
            out[c], out[f"codes_{c}"] = labels[codes], (labels, codes)
            continue
        vals, empty = _floats(table.column(c))
        if c in SENSOR or c == "t_s":
            if empty is not None:
                raise DatasetError("empty value", csv, int(np.argmax(empty)) + 2, c,
                                   hint="every sample needs all six outputs and its time")
            if not np.isfinite(vals).all():
                i = int(np.argmax(~np.isfinite(vals)))
                raise DatasetError(f"not finite: {vals[i]!r}", csv, i + 2, c,
                                   hint="every sample needs six finite outputs and a time: fix or drop the line")
        out[c] = vals
    back = np.flatnonzero(np.diff(out["t_s"]) < 0)
    if len(back):
        raise DatasetError(f"time goes backwards ({out['t_s'][back[0]]:g} s, then {out['t_s'][back[0] + 1]:g} s)",
                           csv, int(back[0]) + 3, "t_s", hint="samples must be in time order")
    for c, allowed in (("kind", KINDS), ("role", ROLES)):
        labels, codes = out[f"codes_{c}"]
        bad = ~np.isin(labels, allowed)[codes]
        if bad.any():
            i = int(np.argmax(bad))
            raise DatasetError(f"{out[c][i]!r} is not one of {', '.join(allowed)}", csv, i + 2, c,
                               hint=f"write one of {', '.join(allowed)} (imu.md §5)")
    table_empty = np.isnan(np.column_stack([out[c] for c in TABLE]))
    if table_empty.any() and not table_empty.all():
        r, k = np.argwhere(table_empty != table_empty[0, 0])[0] if not table_empty[0, 0] else np.argwhere(~table_empty)[0]
        raise DatasetError("turntable columns are given for some samples only", csv, int(r) + 2, TABLE[int(k)],
                           hint="fill all six turntable columns, or leave them empty in every row (hand-held data)")
    return out


def _floats(column: Any) -> tuple[np.ndarray, np.ndarray | None]:
    """A float64 Arrow column as a new array (NaN where empty) and its empty mask (None if no cell is empty).

    Read from the chunks' buffers: Arrow's own conversions would import pandas (a third of a second)."""
    vals, empty = [], []
    for chunk in column.chunks:
        valid, data = chunk.buffers()
        v = np.frombuffer(data, np.float64, len(chunk), 8 * chunk.offset) if data is not None else np.zeros(len(chunk))
        e = np.zeros(len(chunk), bool)
        if chunk.null_count:
            bits = np.unpackbits(np.frombuffer(valid, np.uint8), count=chunk.offset + len(chunk), bitorder="little")
            e = bits[chunk.offset:] == 0
            v = np.where(e, np.nan, v)
        vals.append(v)
        empty.append(e)
    out = np.concatenate(vals) if vals else np.zeros(0)
    mask = np.concatenate(empty) if empty else np.zeros(0, bool)
    return out, (mask if mask.any() else None)


def _labels(column: Any) -> tuple[np.ndarray, np.ndarray]:
    """A dictionary-encoded Arrow column as (sorted distinct labels (str), each row's index into them)."""
    index: dict[str, int] = {}
    parts = []
    for chunk in column.chunks:
        lut = np.array([index.setdefault(v, len(index)) for v in chunk.dictionary.to_pylist()], np.int64)
        idx = chunk.indices
        raw = np.frombuffer(idx.buffers()[1], np.int32, len(idx), 4 * idx.offset)
        parts.append(lut[raw] if len(lut) else raw.astype(np.int64))
    labels = np.array(list(index), dtype=str)
    order = np.argsort(labels)
    rank = np.empty(len(order), np.int64)
    rank[order] = np.arange(len(order))
    codes = rank[np.concatenate(parts)] if parts else np.zeros(0, np.int64)
    return labels[order], codes


def locate_bad_cell(csv: Path, numeric: list[str]) -> None:
    """Raise the DatasetError of the first line the CSV parser refused: one with another number of cells than
    the header (a file cut short, a stray comma), or a cell of a ``numeric`` column that is not a number."""
    import csv as csvmod

    with csv.open(newline="", encoding="utf-8") as fh:
        reader = csvmod.reader(fh)
        head = next(reader)
        cols = [(i, c) for i, c in enumerate(head) if c in numeric]
        for line, cells in enumerate(reader, start=2):
            if len(cells) < len(head):
                raise DatasetError(f"missing: the line has {len(cells)} cells, the header has {len(head)}"
                                   f"{' (the file ends inside this line)' if line == _lines(csv) else ''}", csv, line,
                                   head[len(cells)], hint="complete or drop the line (a copy cut short?)")
            if len(cells) > len(head):
                raise DatasetError(f"{len(cells) - len(head)} cell(s) after it: the line has {len(cells)} cells, the "
                                   f"header has {len(head)}", csv, line, head[-1], hint="remove the stray commas")
            for i, c in cols:
                v = cells[i]
                if v == "":
                    continue
                try:
                    float(v)
                except ValueError:
                    raise DatasetError(f"not a number: {v!r}", csv, line, c, hint="write a number or leave it empty") from None


def _lines(path: Path) -> int:
    """The number of lines of a text file (a last line without its newline counts)."""
    data = path.read_bytes()
    return data.count(b"\n") + (not data.endswith(b"\n"))


def _check_segments(ds: ImuDataset, csv: Path, desc: Path) -> None:
    labels, code = ds.codes("segment")
    counts = np.bincount(code, minlength=len(labels))
    order = np.argsort(code, kind="stable")
    bounds = np.r_[0, np.cumsum(counts)]
    first = first_samples(code, len(labels))
    for li, (label, f, n) in enumerate(zip(labels, first, counts)):
        if n < MIN_SAMPLES:
            raise DatasetError(f"segment {label!r} has {n} sample(s), at least {MIN_SAMPLES} are needed", csv,
                               int(f) + 2, "segment")
        rows = order[bounds[li]: bounds[li + 1]]
        kinds = ds.kind[rows]
        if np.any(kinds != kinds[0]):
            i = rows[np.argmax(kinds != kinds[0])]
            raise DatasetError(f"segment {label!r} changes kind from {kinds[0]!r} to {ds.kind[i]!r}", csv, int(i) + 2, "kind")
        if kinds[0] == "rate" and ds.on_table:
            r = ds.rates_dps[rows]
            change = np.abs(r - r[0]) > RATE_TOL_DPS
            if change.any():
                i, k = np.argwhere(change)[0]
                raise DatasetError(f"the commanded rate of rate segment {label!r} changes ({r[0, k]:g} → {r[i, k]:g} deg/s)",
                                   csv, int(rows[i]) + 2, TABLE[3 + int(k)], hint="split it into one segment per rate")
        if not ds.on_table and kinds[0] in ("static", "rotation"):
            info = ds.segments.get(str(label), {})
            need = ("up_B",) if kinds[0] == "static" else ("axis_B", "rotation_deg")
            if not all(k in info for k in need):
                raise DatasetError(f"segment {label!r} has no turntable angles and no {' and '.join(need)} in 'segments'",
                                   desc, column=f"segments.{label}", hint="list each segment's nominal orientation")


# --------------------------------------------------------------------------------------------------
# Writing
# --------------------------------------------------------------------------------------------------
def write_dataset(ds: ImuDataset, directory: str | Path) -> Path:
    """Write ``dataset.yaml`` and ``samples.csv`` into ``directory``; returns the descriptor's path."""
    import pyarrow as pa
    import pyarrow.csv as pcsv
    import yaml

    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    doc: dict[str, Any] = {"format": FORMAT, "name": ds.name, "sensor": _plain(ds.sensor), "site": _plain(ds.site),
                           "turntable": {"axes": {k: ds.axes[i].tolist() for i, k in enumerate(("outer", "middle", "inner"))}}}
    if ds.noise:
        doc["noise"] = _plain(ds.noise)
    if ds.segments:
        doc["segments"] = _plain(ds.segments)
    if ds.truth:
        doc["truth"] = _plain(ds.truth)
    (out / "dataset.yaml").write_text(yaml.safe_dump(doc, sort_keys=False, allow_unicode=True), encoding="utf-8")
    y = ds.y.copy()
    if (ds.sensor.get("units") or {}).get("gyr") == "deg/s":
        y[:, 3:] = np.rad2deg(y[:, 3:])
    data: dict[str, Any] = {"t_s": ds.t_s, "segment": ds.segment.astype(str), "kind": ds.kind.astype(str)}
    for k, c in enumerate(TABLE):
        v = (ds.angles_deg if k < 3 else ds.rates_dps)[:, k % 3]
        data[c] = pa.array(v, mask=~np.isfinite(v))
    for k, c in enumerate(SENSOR):
        data[c] = y[:, k]
    data["role"] = ds.role.astype(str)
    buf = io.BytesIO()
    buf.write((",".join(COLUMNS) + "\n").encode())
    pcsv.write_csv(pa.table(data), buf, pcsv.WriteOptions(include_header=False, quoting_style="none"))
    (out / SAMPLES).write_bytes(buf.getvalue())
    return out / "dataset.yaml"


def _plain(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple, np.ndarray)):
        return [_plain(v) for v in x]
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    return x
