"""Candidate swept tracks: per FOV a raster of lines swept at constant rate, frames captured all along.

A :class:`SweepCandidate` names the sweep axis (outer or middle), the raster's half width (the lines run over
±``half_width_deg`` of the sweep axis about the FOV's station, ``lines`` of them evenly spaced over ±half width of
the other axis), the inner-axis stations (as :mod:`.tracks`), the passes over the raster (each pass after the
first runs the lines in reverse order: revisits that decorrelate time from position, for the drifts) and the rate
(deg/s). Each line keeps its direction on every pass (alternating from line to line), so a pass begins with a
move back along its first line: a sweep never starts exactly where the last one stopped (the dry run would then
count a settle or not by rounding). Each line is cut to the part whose star stays its a-priori margin (:mod:`.margin`) inside
the image at the nominal values. A line from A to B at rate R captures N = ⌊T / P⌋ frames (T = |B − A| / |R|, P the frame
period; the ``sweep`` step's default), frame k from k·T/N after A; its angles are those of its exposure's
mid-time, A + sign·|R|·(k·T/N + P/2), its time the exposure's start (as the data set of a swept run holds them).

Angles deg (outer, middle, inner), the inner angle folded into [−180, 180); times s.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np

from metrostand.plugins.multifov.model import Observations
from metrostand.plugins.multifov.sweep import Line
from metrostand.plugins.multifov.track import Track, station_centre
from metrostand.steps import wrap_deg

from .labtime import AXES, StandTiming
from .margin import DEFAULT, APriori, EdgeMargin
from .tracks import nominal_model, timed_track, visible

SAMPLE_DEG = 0.02  # spacing of the visibility test along a line
# the field's scan, ± twice the paper's FOVs' half field (a wider field counts as 10°), and its step
FIELD_SCAN_DEG, FIELD_SAMPLE_DEG = 10.0, 0.005


@dataclass(frozen=True)
class SweepCandidate:
    """A swept track family member (deg, deg/s)."""

    axis: str = "outer"
    half_width_deg: float = 4.75
    lines: int = 3
    inner_stations: int = 1
    passes: int = 1
    rate_deg_s: float = 0.1
    kind: str = "sweep"

    @property
    def spacing_deg(self) -> float:
        return 2.0 * self.half_width_deg / max(self.lines - 1, 1)

    def with_rate(self, rate: float) -> SweepCandidate:
        return replace(self, rate_deg_s=float(rate))

    def to_json(self) -> dict[str, Any]:
        return {**asdict(self), "spacing_deg": self.spacing_deg}


@dataclass
class SweepLayout:
    """Per FOV in visiting order: its id, station (3,) deg, and its lines: start angles (m, 3) deg (the sweep axis
    at A), the sweep axis index (m,) and the end B (m,) deg."""

    fovs: list[int]
    stations: list[np.ndarray]
    starts: list[np.ndarray]
    axis: list[np.ndarray]
    ends: list[np.ndarray]

    def lines(self) -> int:
        return sum(len(s) for s in self.starts)

    def shortest_deg(self) -> float:
        """The shortest line (deg): above |R| = shortest / frame period a line would hold no frame."""
        return min(float(np.min(np.abs(e - s[np.arange(len(s)), a]))) for s, a, e in zip(self.starts, self.axis, self.ends) if len(s))


def _visible_span(margin: EdgeMargin, fid: int, line: np.ndarray, j: int) -> tuple[float, float] | None:
    """The first and last angle (deg) of axis ``j`` along ``line`` (samples (n, 3)) whose star is inside the image."""
    inside = np.flatnonzero(visible(margin, fid, line))
    return None if len(inside) < 2 else (float(line[inside[0], j]), float(line[inside[-1], j]))


WIDTH_STEP_DEG = 0.25  # the step of the half widths that follow the usable field (grids, rasters, the bounds' pools)


def steps_beyond(field_deg: float) -> int:
    """The number of :data:`WIDTH_STEP_DEG` steps of the first multiple at or beyond ``field_deg``."""
    return math.ceil(field_deg / WIDTH_STEP_DEG - 1e-9)


def usable_field(nominal: dict[str, Any], prior: APriori = DEFAULT) -> dict[str, float]:
    """The usable half field (deg) along outer and along middle: the least, over the FOVs, half extent of the line
    along that axis through the FOV's station (inner axis at 0) whose star stays its a-priori edge margin inside the
    image (cut as a raster's line is); the narrower side of the image after the margin (0 where a station's star is
    not inside)."""
    margin = EdgeMargin(*nominal_model(nominal), prior)
    along = np.arange(-FIELD_SCAN_DEG, FIELD_SCAN_DEG + 1e-9, FIELD_SAMPLE_DEG)
    least = {AXES[j]: math.inf for j in range(2)}
    for f in nominal["sensor"]["fovs"]:
        centre = np.array(station_centre(f, 0.0))
        centre[2] = wrap_deg(centre[2])
        for j in range(2):
            line = np.tile(centre, (len(along), 1))
            line[:, j] += along
            span = _visible_span(margin, int(f["id"]), line, j)
            half = 0.0 if span is None else max(0.0, min(centre[j] - span[0], span[1] - centre[j]))
            least[AXES[j]] = min(least[AXES[j]], half)
    return least


def field_half_width(nominal: dict[str, Any], prior: APriori = DEFAULT) -> float:
    """The usable half field (deg) over both sweep axes: the narrower of :func:`usable_field`'s."""
    return min(usable_field(nominal, prior).values())


def sweep_layout(nominal: dict[str, Any], cand: SweepCandidate, prior: APriori = DEFAULT) -> SweepLayout:
    """The visible lines of ``cand`` for the FOVs of a nominal block, in visiting order."""
    margin = EdgeMargin(*nominal_model(nominal), prior)  # each FOV's a-priori covariance once, for every line
    j, c = AXES.index(cand.axis), 1 - AXES.index(cand.axis)  # sweep axis, cross axis (outer <-> middle)
    h = cand.half_width_deg
    along = np.arange(-h, h + 1e-9, SAMPLE_DEG)
    cross = np.linspace(-h, h, cand.lines) if cand.lines > 1 else np.zeros(1)
    out = SweepLayout([], [], [], [], [])
    for f in nominal["sensor"]["fovs"]:
        fid = int(f["id"])
        starts, ends = [], []
        for s in range(cand.inner_stations):
            centre = np.array(station_centre(f, 360.0 * s / cand.inner_stations))
            centre[2] = wrap_deg(centre[2])
            spans = []
            for x in cross:
                line = np.tile(centre, (len(along), 1))
                line[:, j] += along
                line[:, c] += x
                span = _visible_span(margin, fid, line, j)
                if span is not None:
                    spans.append((line[0], span))
            for k in range(cand.passes):
                order = range(len(spans)) if k % 2 == 0 else range(len(spans) - 1, -1, -1)
                for i in order:
                    base, (a, b) = spans[i]
                    forward = i % 2 == 0  # each line keeps its direction: a pass never starts where the last one ended
                    start = base.copy()
                    start[j] = a if forward else b
                    starts.append(start)
                    ends.append(b if forward else a)
        o, m, i = station_centre(f, 0.0)
        out.fovs.append(fid)
        out.stations.append(np.array([o, m, wrap_deg(i)]))
        out.starts.append(np.array(starts).reshape(-1, 3))
        out.axis.append(np.full(len(starts), j))
        out.ends.append(np.array(ends, float))
    return out


def lines_of(starts: np.ndarray, axis: np.ndarray, ends: np.ndarray, rate: float, period: float) -> list[Line]:
    """The sweep step's timing of each line (:class:`~..multifov.sweep.Line`, its default frames)."""
    speed = abs(rate)
    return [Line(float(s[j]), float(e), math.copysign(speed, e - s[j]), period, Line.fitting(s[j], e, speed, period))
            for s, j, e in zip(starts, axis, ends)]


@dataclass
class SweptFrames:
    """Every frame of a swept track: FOV, mid-exposure angles (n, 3) deg, exposure start (s), its line (index over
    the track); ``seconds`` the track's lab time."""

    fov: np.ndarray
    angles_deg: np.ndarray
    t_s: np.ndarray
    line: np.ndarray
    seconds: float

    def track(self) -> Track:
        """Each frame its own point (one frame a point at its mid-exposure angles)."""
        point = np.concatenate([np.arange(np.sum(self.fov == f)) for f in dict.fromkeys(self.fov.tolist())])
        return Track(self.fov, point, self.angles_deg, self.t_s[:, None], np.zeros(len(self.fov), bool))


def swept_frames(lay: SweepLayout, cand: SweepCandidate, timing: StandTiming) -> SweptFrames:
    """The frames of a layout swept at ``cand``'s rate with the stand's times (FOVs visited in order, a move to each
    FOV's station first, as ``select_fov`` does)."""
    period, rate = timing.frame_period_s, abs(cand.rate_deg_s)
    t, here = 0.0, None
    fov, ang, ts, line = [], [], [], []
    n_line = 0
    for fid, station, starts, axis, ends in zip(lay.fovs, lay.stations, lay.starts, lay.axis, lay.ends):
        if here is not None:
            t += float(timing.move_seconds(here[None], station[None])[0])
        lines = lines_of(starts, axis, ends, rate, period)
        nf = np.array([ln.frames for ln in lines], int)
        r = np.full(len(starts), rate)
        back, rest = timing.sweep_ends(starts, axis, ends, r)
        lead, dur = timing.sweep_seconds(np.vstack([station[None], rest[:-1]]), back, starts, axis, ends, r, nf)
        begin = t + np.concatenate([[0.0], np.cumsum(dur)[:-1]])
        t += float(dur.sum())
        here = rest[-1] if len(starts) else station
        rows = np.repeat(np.arange(len(starts)), nf)
        a = starts[rows].copy()
        a[np.arange(len(rows)), axis[rows]] = np.concatenate([ln.mid_deg() for ln in lines])
        exposed = np.concatenate([ln.starts_s() for ln in lines])  # exposure starts after the axis passed A
        fov.append(np.full(len(rows), fid))
        ang.append(a)
        ts.append(begin[rows] + lead[rows] + exposed)
        line.append(rows + n_line)
        n_line += len(starts)
    cat = (lambda x, shape: np.concatenate(x) if x else np.zeros(shape))
    return SweptFrames(cat(fov, 0).astype(int), cat(ang, (0, 3)), cat(ts, 0), cat(line, 0).astype(int), t)


def smear_px(nominal: dict[str, Any], obs: Observations, axis: np.ndarray, rate: float, period: float) -> np.ndarray:
    """The image displacement (n, 2) px of the star over an exposure at ``rate`` deg/s of axis ``axis`` (index per
    row) about each row's angles (nominal values): the smear vector."""
    model, p = nominal_model(nominal)
    half = np.zeros_like(obs.angles_deg)
    half[np.arange(len(half)), axis] = 0.5 * rate * period
    ends = [model.predict(p, Observations(obs.fov, obs.angles_deg + s * half, obs.t_s, t0_fov=obs.t0_fov))[0] for s in (1, -1)]
    return ends[0] - ends[1]


def frame_axes(lay: SweepLayout, frames: SweptFrames) -> np.ndarray:
    """The sweep axis index of each frame."""
    return np.concatenate(lay.axis)[frames.line]


def grouped(frames: SweptFrames, per_row: int) -> tuple[Observations, np.ndarray, np.ndarray]:
    """Consecutive frames of a line in groups of up to ``per_row``: one row at the group's mean angles and time
    (midpoint quadrature of the information) with its frame count, and the index of its first frame."""
    n = len(frames.fov)
    first = np.flatnonzero(np.r_[True, frames.line[1:] != frames.line[:-1]])
    pos = np.arange(n) - np.repeat(first, np.diff(np.r_[first, n]))
    group = np.cumsum(np.r_[True, (pos[1:] % per_row == 0) | (frames.line[1:] != frames.line[:-1])]) - 1
    count = np.bincount(group).astype(float)
    mean = lambda x: np.stack([np.bincount(group, x[:, i]) for i in range(x.shape[1])], 1) / count[:, None]  # noqa: E731
    lead = np.flatnonzero(np.r_[True, group[1:] != group[:-1]])
    obs = Observations(frames.fov[lead], mean(frames.angles_deg), mean(frames.t_s[:, None])[:, 0],
                       t0_fov={int(f): float(frames.t_s[frames.fov == f].min()) for f in np.unique(frames.fov)})
    return obs, count, lead


def rows_per_line(n_frames: int, lines: int, target_rows: int = 40) -> int:
    """Frames per quadrature row so that each line has about ``target_rows`` rows (1: every frame its own row)."""
    return max(1, math.ceil(n_frames / max(lines, 1) / target_rows))


def track_of(lay: Any, cand: Any, timing: StandTiming) -> tuple[Track, float]:
    """The :class:`~..multifov.track.Track` of a designed layout, stop and stare (a :class:`.tracks.Layout`) or swept
    (every frame its own point), and its lab time (s)."""
    if isinstance(cand, SweepCandidate):
        fr = swept_frames(lay, cand, timing)
        return fr.track(), fr.seconds
    return timed_track(lay, cand, timing)
