"""``multifov-dataset/1`` (docs/conventions.md §7): a YAML descriptor plus a CSV of frames.

:func:`read_dataset` rejects, naming file, line and column: a missing column, a non-numeric or
non-finite value, an unknown FOV id, a centroid outside the image, a point whose frames disagree on
the turntable angles (and, beyond section 7, on the role), and a row repeating another's (fov, point,
frame). The CSV is parsed with numpy in one pass; only when something is wrong does a line-by-line
scan locate it. :func:`load_any` also accepts a run
log (``.mcap``): its point records and the stand's ``nominal.multifov`` section.
"""
from __future__ import annotations

import io
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from metrostand.errors import UserError, read_text

from . import rotations as rz
from .model import Geometry, Observations
from .protocols import fov_values

FORMAT = "multifov-dataset/1"
NUMERIC = ("fov", "point", "frame", "t_s", "outer_deg", "middle_deg", "inner_deg", "u_px", "v_px")
INTEGER = ("fov", "point", "frame")
ANGLES = ("outer_deg", "middle_deg", "inner_deg")
ANGLE_TOL_DEG = 1e-9
DUPLICATES_NAMED = 5  # duplicated rows named in the rejection (their count is always given)
CELL_HINT = "write the measured number there, or remove the row of a frame that has none"


class DatasetError(UserError, ValueError):
    """A rejected data set: ``path``, ``line`` and ``column`` (1-based; None when not applicable), ``field``."""

    def __init__(self, message: str, path: str | Path, line: int | None = None, column: int | None = None,
                 field: str | None = None, hint: str | None = None):
        self.path, self.column, self.field, self.reason = str(path), column, field, message
        super().__init__(f"{field + ': ' if field else ''}{message}", file=self.path, line=line, col=column, hint=hint)


@dataclass
class Frames:
    """The frames table, one row per frame: ids, turntable angles (n, 3) deg, centroids (n, 2) px, test flag."""

    fov: np.ndarray
    point: np.ndarray
    frame: np.ndarray
    t_s: np.ndarray
    angles_deg: np.ndarray
    uv_px: np.ndarray
    test: np.ndarray

    def __len__(self) -> int:
        return len(self.fov)


@dataclass
class Dataset:
    """A data set: nominal descriptor (file units, deg) and its frames."""

    name: str
    pixel_pitch_mm: float
    image_size_px: tuple[int, int]
    fovs: list[dict[str, Any]]
    axes: np.ndarray
    star_nominal: dict[str, float]
    centroid_sigma_px: float | None
    frames: Frames
    path: Path | None = None
    observations: Path | None = None  # the observations CSV the frames were read from, in its row order
    extra: dict[str, Any] = field(default_factory=dict)

    def files(self) -> list[Path]:
        """The files the data set was read from: its descriptor and its observations (none for a run log's)."""
        return [self.path, self.observations] if self.path is not None and self.observations is not None else []

    @classmethod
    def from_nominal(cls, nominal: dict[str, Any], frames: Frames, name: str = "", **extra: Any) -> Dataset:
        """From a nominal block (``sensor``, ``turntable``, ``star_simulator``, ``centroid_sigma_px``)."""
        sensor, axes = nominal["sensor"], nominal.get("turntable", {}).get("axes")
        ax = np.eye(3) if axes is None else np.array([axes["outer"], axes["middle"], axes["inner"]], float)
        return cls(name, float(sensor["pixel_pitch_mm"]), tuple(int(x) for x in sensor["image_size_px"]),
                   [dict(f) for f in sensor["fovs"]], ax, dict(nominal.get("star_simulator", {"alpha_deg": 0, "beta_deg": 90})),
                   nominal.get("centroid_sigma_px"), frames, extra=extra)

    @property
    def fov_ids(self) -> tuple[int, ...]:
        return tuple(int(f["id"]) for f in self.fovs)

    def nominal_block(self) -> dict[str, Any]:
        return {"sensor": {"pixel_pitch_mm": self.pixel_pitch_mm, "image_size_px": list(self.image_size_px),
                           "fovs": self.fovs},
                "turntable": {"axes": dict(zip(("outer", "middle", "inner"), self.axes.tolist()))},
                "star_simulator": self.star_nominal, "centroid_sigma_px": self.centroid_sigma_px}

    def geometry(self) -> Geometry:
        star = rz.star_vector(np.deg2rad(self.star_nominal["alpha_deg"]), np.deg2rad(self.star_nominal["beta_deg"]))
        return Geometry(self.pixel_pitch_mm, self.image_size_px, self.fov_ids, self.axes, star)

    def nominal_values(self) -> dict[int, dict[str, float]]:
        """Nominal per-FOV values in model units (rad, mm, px): the start of a fit."""
        return {int(f["id"]): fov_values(f) for f in self.fovs}

    def point_index(self) -> tuple[np.ndarray, np.ndarray]:
        """Unique (fov, point) order (sorted by FOV, then point) and the inverse index of every frame."""
        fr = self.frames
        key = fr.fov.astype(np.int64) * (int(fr.point.max(initial=0)) + 1) + fr.point
        uniq, first, inv = np.unique(key, return_index=True, return_inverse=True)
        return first, inv

    def frame_sigma(self) -> float | None:
        """Single-frame centroid σ (px) estimated from the scatter of frames about their point means (pooled)."""
        first, inv = self.point_index()
        n = np.bincount(inv)
        dof = int(np.sum(n - 1))
        if dof <= 0:
            return None
        uv = self.frames.uv_px
        mean = np.stack([np.bincount(inv, uv[:, k]) / n for k in range(2)], 1)
        return float(np.sqrt(np.sum((uv - mean[inv]) ** 2) / (2 * dof)))

    def points(self) -> Observations:
        """Observations averaged per point: mean centroid and time, σ/√n_frames when σ is known."""
        fr = self.frames
        first, inv = self.point_index()
        n = np.bincount(inv).astype(float)
        uv = np.stack([np.bincount(inv, fr.uv_px[:, k]) / n for k in range(2)], 1)
        t = np.bincount(inv, fr.t_s) / n
        sigma = self.centroid_sigma_px / np.sqrt(n) if self.centroid_sigma_px else None
        t0 = {int(f): float(fr.t_s[fr.fov == f].min()) for f in np.unique(fr.fov)}
        return Observations(fr.fov[first], fr.angles_deg[first], t, uv, sigma, fr.point[first], fr.test[first], t0)

    def csv_lines(self, rows: Sequence[int] | np.ndarray) -> list[int | None]:
        """File lines (1-based) of frame ``rows`` in the observations CSV (None when not read from one)."""
        if self.observations is None:
            return [None] * len(rows)
        lines = _line_numbers(self.observations.read_text(encoding="utf-8"))
        return [int(lines[i]) for i in rows]

    def summary(self) -> dict[str, Any]:
        fr = self.frames
        first, _ = self.point_index()
        return {"name": self.name, "path": str(self.path) if self.path else None, "frames": int(len(fr)),
                "points": int(len(first)), "test_points": int(fr.test[first].sum()), "fovs": list(self.fov_ids),
                "centroid_sigma_px": self.centroid_sigma_px, "frame_scatter_sigma_px": self.frame_sigma()}


# --------------------------------------------------------------------------------------------------
# Reading
# --------------------------------------------------------------------------------------------------
def read_dataset(path: str | Path) -> Dataset:
    """Read and check a ``multifov-dataset/1`` descriptor and its CSV; :class:`DatasetError` on rejection."""
    from metrostand.validation import ValidationFailed, load_schema, load_yaml, nonfinite_issues, schema_issues

    path = Path(path)
    try:
        data, marks, _ = load_yaml(path)
    except ValidationFailed as exc:
        i = exc.issues[0]
        raise DatasetError(i.message, i.file, i.line or None, i.col or None, i.path or None) from None
    issues = schema_issues(data, load_schema("multifov-dataset-1.schema.json"), marks) + nonfinite_issues(data, marks)
    if issues:
        i = min(issues, key=lambda i: (i.line, i.col))
        raise DatasetError(i.message, path, i.line, i.col, i.path or None)
    ids = [int(f["id"]) for f in data["sensor"]["fovs"]]
    for k, fid in enumerate(ids):
        if fid in ids[:k]:
            line, col = marks.at(("sensor", "fovs", k, "id"))
            raise DatasetError(f"duplicate FOV id {fid}", path, line, col, f"sensor.fovs[{k}].id")
    csv_path = (path.parent / data["observations"]).resolve()
    frames = read_frames(csv_path, ids, tuple(data["sensor"]["image_size_px"]))
    extra = {k: v for k, v in data.items() if k not in ("format", "name", "sensor", "turntable", "star_simulator",
                                                         "centroid_sigma_px", "observations")}
    ds = Dataset.from_nominal(data, frames, str(data.get("name", path.stem)), **extra)
    ds.path, ds.observations = path, csv_path
    return ds


def _line_numbers(text: str) -> np.ndarray:
    """File line (1-based) of each data row of a CSV text (blank lines skipped, header is line 1)."""
    lines = text.split("\n")
    return np.array([i + 1 for i, ln in enumerate(lines[1:], 1) if ln.strip()], dtype=int)


def _locate_bad_cell(text: str, path: Path, header: list[str], cols: Sequence[int]) -> DatasetError:
    """Line-by-line scan for the first row with a wrong field count or a non-numeric cell."""
    for lineno, ln in enumerate(text.split("\n")[1:], 2):
        if not ln.strip():
            continue
        cells = ln.split(",")
        if len(cells) != len(header):
            return DatasetError(f"expected {len(header)} fields, found {len(cells)}", path, lineno, None, None,
                                hint="give the row one value per column of the header")
        for c in cols:
            try:
                float(cells[c])
            except ValueError:
                return DatasetError(f"non-numeric value {cells[c].strip()!r}", path, lineno, c + 1, header[c], hint=CELL_HINT)
    return DatasetError("cannot parse the table", path, None, None, None)


def read_frames(csv_path: Path, fov_ids: Sequence[int], image_size_px: tuple[int, int]) -> Frames:
    """Parse and check the observations CSV (docs/conventions.md §7)."""
    text = read_text(csv_path, "CSV")
    head, _, body = text.partition("\n")
    header = [h.strip() for h in head.split(",")]
    for name in NUMERIC:
        if name not in header:
            raise DatasetError(f"missing column {name!r} (header: {', '.join(header)})", csv_path, 1, None, name,
                               hint=f"give the header the columns {', '.join(NUMERIC)} (docs/conventions.md §7)")
    cols = [header.index(n) for n in NUMERIC]
    try:
        table = np.loadtxt(io.StringIO(body), delimiter=",", usecols=cols, ndmin=2, dtype=float, comments=None)
    except ValueError:
        raise _locate_bad_cell(text, csv_path, header, cols) from None
    if table.shape[0] == 0:
        raise DatasetError("no observations", csv_path, 2, None, None, hint="export or simulate the data set again")
    lines: np.ndarray | None = None

    def reject(row: int, name: str, message: str, hint: str) -> DatasetError:
        nonlocal lines
        if lines is None:
            lines = _line_numbers(text)
        return DatasetError(message, csv_path, int(lines[row]), header.index(name) + 1, name, hint=hint)

    bad = ~np.isfinite(table)
    if bad.any():
        row, c = np.argwhere(bad)[0]
        raise reject(row, NUMERIC[c], f"non-finite value {table[row, c]!r}", CELL_HINT)
    for name in INTEGER:
        v = table[:, NUMERIC.index(name)]
        nonint = np.flatnonzero(v != np.round(v))
        if len(nonint):
            raise reject(nonint[0], name, f"expected an integer, got {v[nonint[0]]!r}", f"write {name} as a whole number")
    fov = table[:, 0].astype(int)
    unknown = np.flatnonzero(~np.isin(fov, np.asarray(fov_ids)))
    if len(unknown):
        raise reject(unknown[0], "fov", f"unknown FOV id {fov[unknown[0]]} (descriptor ids: {', '.join(map(str, fov_ids))})",
                     "fix the id, or describe that FOV in the descriptor's sensor.fovs")
    width, height = image_size_px
    for name, k, size in (("u_px", 7, width), ("v_px", 8, height)):
        out = np.flatnonzero((table[:, k] < 0) | (table[:, k] > size))
        if len(out):
            raise reject(out[0], name, f"centroid {table[out[0], k]!r} outside the image (0 .. {size} px)",
                         "check the centroid and the descriptor's sensor.image_size_px")
    test = np.zeros(len(table), bool)
    if "role" in header:
        ri = header.index("role")
        roles = np.array([ln.split(",")[ri].strip() for ln in body.split("\n") if ln.strip()])
        wrong = np.flatnonzero((roles != "cal") & (roles != "test"))
        if len(wrong):
            raise reject(wrong[0], "role", f"role must be 'cal' or 'test', got {roles[wrong[0]]!r}", "write cal or test")
        test = roles == "test"
    point = table[:, 1].astype(int)
    key = fov.astype(np.int64) * (int(point.max(initial=0)) + 1) + point
    _, first, inv = np.unique(key, return_index=True, return_inverse=True)
    frame = table[:, 2].astype(int)
    _, once, again = np.unique(key * (int(frame.max(initial=0)) + 1) + frame, return_index=True, return_inverse=True)
    dup = np.flatnonzero(once[again] != np.arange(len(table)))  # rows repeating an earlier (fov, point, frame)
    if len(dup):
        lines = _line_numbers(text)
        named = ", ".join(f"{lines[r]} (= {lines[once[again[r]]]})" for r in dup[:DUPLICATES_NAMED])
        more = f" and {len(dup) - DUPLICATES_NAMED} more" if len(dup) > DUPLICATES_NAMED else ""
        r = dup[0]
        raise reject(r, "frame", f"frame {frame[r]} of point {point[r]} of FOV {fov[r]} appears twice: {len(dup)} duplicated "
                                 f"row{'s' * (len(dup) > 1)}, lines {named}{more} (fov, point, frame must be unique)",
                     "remove the repeated rows")
    angles = table[:, 4:7]
    diff = np.abs(angles - angles[first][inv]) > ANGLE_TOL_DEG
    if diff.any():
        row, c = np.argwhere(diff)[0]
        ref = first[inv[row]]
        if lines is None:
            lines = _line_numbers(text)
        raise reject(row, ANGLES[c], f"frames of point {point[row]} of FOV {fov[row]} disagree on the turntable angles: "
                                     f"{angles[row, c]!r} here, {angles[ref, c]!r} on line {lines[ref]}",
                     "give every frame of a point its angles, or number the frames at other angles as another point")
    mixed = np.flatnonzero(test != test[first][inv])
    if len(mixed):
        raise reject(mixed[0], "role", f"frames of point {point[mixed[0]]} of FOV {fov[mixed[0]]} disagree on the role",
                     "give every frame of a point the same role")
    return Frames(fov, point, frame, table[:, 3], np.ascontiguousarray(angles),
                  np.ascontiguousarray(table[:, 7:9]), test)


# --------------------------------------------------------------------------------------------------
# Writing, run logs
# --------------------------------------------------------------------------------------------------
def write_dataset(ds: Dataset, directory: str | Path, stem: str = "dataset") -> Path:
    """Write ``<stem>.yaml`` and ``observations.csv`` into ``directory``; returns the descriptor's path."""
    import yaml

    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    fr = ds.frames
    doc = {"format": FORMAT, "name": ds.name, **ds.nominal_block(), "observations": "observations.csv", **ds.extra}
    if doc["centroid_sigma_px"] is None:
        del doc["centroid_sigma_px"]
    (d / f"{stem}.yaml").write_text(yaml.safe_dump(_plain(doc), sort_keys=False), encoding="utf-8")
    num = np.column_stack([fr.t_s, fr.angles_deg, fr.uv_px])
    body = io.StringIO()
    np.savetxt(body, num, fmt="%.17g", delimiter=",")
    rows = body.getvalue().split("\n")
    role = np.where(fr.test, "test", "cal")
    out = ["fov,point,frame,t_s,outer_deg,middle_deg,inner_deg,u_px,v_px,role"]
    out += [f"{a},{b},{c},{r},{e}" for a, b, c, r, e in zip(fr.fov.tolist(), fr.point.tolist(), fr.frame.tolist(), rows, role)]
    (d / "observations.csv").write_text("\n".join(out) + "\n", encoding="utf-8")
    return d / f"{stem}.yaml"


def _plain(x: Any) -> Any:
    """numpy scalars and arrays to plain Python for YAML."""
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, np.ndarray):
        return _plain(x.tolist())
    if isinstance(x, np.generic):
        return x.item()
    return x


def dataset_from_points(points: Sequence[Any], nominal: dict[str, Any], name: str = "") -> Dataset:
    """A data set from core PointRecords (the spots of each point's own FOV) and a nominal block."""
    from .spots import SPOTS, fov_of

    cols: dict[str, list] = {k: [] for k in ("fov", "point", "frame", "t", "ang", "uv", "test")}
    for p in points:
        fov = fov_of(p)
        if fov is None:
            continue
        ang = [p.angles_deg[a] for a in ("outer", "middle", "inner")]
        j = 0
        for r in p.readings:
            for t, rows in zip(r.t_s.tolist(), r.values.get(SPOTS.name, ())):
                for row in rows:
                    if row[0] == fov:
                        cols["fov"].append(fov)
                        cols["point"].append(p.index)
                        cols["frame"].append(j)
                        cols["t"].append(t)
                        cols["ang"].append(ang)
                        cols["uv"].append((float(row[1]), float(row[2])))
                        cols["test"].append(p.role == "test")
                j += 1
    if not cols["fov"]:
        raise ValueError("the run has no star centroids in the FOVs of its points")
    frames = Frames(np.array(cols["fov"], int), np.array(cols["point"], int), np.array(cols["frame"], int),
                    np.array(cols["t"], float), np.array(cols["ang"], float).reshape(-1, 3),
                    np.array(cols["uv"], float).reshape(-1, 2), np.array(cols["test"], bool))
    return Dataset.from_nominal(nominal, frames, name)


def dataset_from_run(points: Sequence[Any], ctx: Any, analysis: str) -> Dataset:
    """A data set from an analysis step's point records and its stand's ``nominal.multifov`` section
    (``ctx``: the :class:`~metrostand.hooks.AnalysisContext`; ``analysis`` names the step in the error)."""
    from .nominal import of_stand

    nominal = getattr(ctx, "nominal", None) or of_stand(ctx.stand)
    if not nominal:
        raise ValueError(f"{analysis} needs the stand's nominal.multifov section (sensor, turntable, star_simulator)")
    ds = dataset_from_points(points, nominal, str((ctx.stand or {}).get("name", "run")))
    ds.extra["serial"] = str((getattr(ctx, "unit", None) or {}).get("serial") or "")  # the unit under test's
    return ds


def dataset_from_runlog(path: str | Path, warn: Callable[[str], None] | None = None, reader: Any = None) -> Dataset:
    """A data set from a run log: its ``/run/point`` records and the stand's ``nominal.multifov`` section
    (``dataset_nominal`` in logs written before it); ``reader``: the log's :class:`~metrostand.runlog.RunLogReader`
    when the caller read it already (else it is read here).

    A log that is not MCAP, not a run log or holds no point is a UserError; a partial one (truncated,
    or fewer points than its run planned) is used as it is, after ``warn`` got one line saying so with
    the points found per FOV.
    """
    import yaml

    from metrostand.runlog import RunLogReader

    from .nominal import of_stand

    reader = RunLogReader(path) if reader is None else reader
    reader.require_run()
    partial = reader.partial()
    points = reader.points()
    if not points:
        raise UserError("holds no completed point" + (f" ({partial.what})" if partial else ""), file=path,
                        hint=partial.hint if partial else "calibrate a run log that measured points")
    if partial is not None and warn is not None:
        per_fov: dict[Any, int] = {}
        for p in points:
            per_fov[p.tags.get("fov")] = per_fov.get(p.tags.get("fov"), 0) + 1
        found = ", ".join(f"FOV {fov}: {n}" for fov, n in per_fov.items())
        warn(str(UserError(f"{partial.what}; using the {len(points)} points found ({found})", file=path, hint=partial.hint)))
    nominal = of_stand(yaml.safe_load(reader.attachments["stand"]))  # the stand file, attached by the engine (core/session.py)
    if nominal is None:
        raise DatasetError("the run log's stand has no nominal.multifov section", path)
    try:
        ds = dataset_from_points(points, nominal, Path(path).stem)
    except DatasetError:
        raise
    except ValueError as exc:  # no centroid in the points' FOVs
        raise DatasetError(str(exc), path) from None
    ds.path = Path(path)
    ds.extra["serial"] = str((reader.run_info().get("unit_under_test") or {}).get("serial") or "")
    return ds


def load_any(path: str | Path, warn: Callable[[str], None] | None = None, reader: Any = None) -> Dataset:
    """A data set descriptor (.yaml/.yml) or a run log (.mcap; ``warn`` and ``reader`` as in :func:`dataset_from_runlog`)."""
    path = Path(path)
    if path.suffix.lower() == ".mcap":
        return dataset_from_runlog(path, warn, reader)
    return read_dataset(path)
