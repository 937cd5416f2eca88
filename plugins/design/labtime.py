"""Time on the real stand of a track, by the dry run's model (:mod:`metrostand.plan`).

Stop and stare: per move the slowest axis' trapezoidal move (rate and acceleration limits of the stand's axes,
:meth:`~metrostand.kinematics.AxisKinematics.move_time`) plus that axis' settle; then the procedure's own
settle (a ``sleep``) and ``frames`` exposures of the sensor's frame period.

Sweep (a rate segment): the move to the line's start backed off by the ramp distance R²/(2a), the ramp up to
the rate R (|R|/a, a the axis' effective acceleration limit, :class:`~metrostand.kinematics.RateRamp`), the
constant rate from A to B (|B − A|/|R|, or the frames' exposures if they take longer), the ramp down and
the axis' settle; the axis ends R²/(2a) beyond B (a vectorised form of the ``sweep`` step's
:class:`~metrostand.plugins.multifov.sweep.Line`, whose frames and mid-exposure angles :mod:`.sweeps` takes).

The search evaluates thousands of candidate tracks with this vectorised form; :func:`plan_seconds` gives the
dry run's figure of a written procedure, and a test checks that the two agree.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from metrostand.errors import UserError
from metrostand.kinematics import AxisKinematics
from metrostand.plan import DEFAULT_FRAME_PERIOD_S, kinematics_of
from metrostand.registry import default_registry
from metrostand.session import check, prepare
from metrostand.stand import build_stand, declared_limits, effective_limits, load_stand

AXES = ("outer", "middle", "inner")


@dataclass
class StandTiming:
    """The stage's axes (outer, middle, inner) as the dry run sees them and the sensor's frame period (s)."""

    stage: str
    sensor: str
    axes: dict[str, AxisKinematics]
    frame_period_s: float
    limits: dict[str, Any]

    def move_seconds(self, start: np.ndarray, end: np.ndarray) -> np.ndarray:
        """Per row, move (slowest axis) plus its settle from angles ``start`` to ``end`` (n, 3) deg; 0 for no move."""
        d = np.abs(np.asarray(end, float) - np.asarray(start, float))
        out = np.zeros(len(d))
        for j, name in enumerate(AXES):
            k = self.axes[name]
            out = np.maximum(out, np.where(d[:, j] > 0, k.move_time(d[:, j]) + k.settle_s, 0.0))
        return out

    def accel(self, axis: np.ndarray) -> np.ndarray:
        """The effective acceleration limit (deg/s²) of each axis index (0 outer, 1 middle, 2 inner) in ``axis``."""
        return np.array([self.limits[a].max_accel_deg_s2 for a in AXES])[np.asarray(axis, int)]

    def sweep_ends(self, start: np.ndarray, axis: np.ndarray, to_deg: np.ndarray, rate: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
        """Per row a sweep of axis ``axis`` (index) from the angles ``start`` (n, 3) deg (the line's start A on that
        axis, the other axes where they stay) to ``to_deg`` at ``rate`` deg/s: where it begins (A backed off by the
        ramp distance) and where the stage comes to rest (R²/(2a) beyond B), both (n, 3) deg."""
        rows, ax = np.arange(len(start)), np.asarray(axis, int)
        r, acc = np.abs(np.asarray(rate, float)), self.accel(ax)
        sign = np.sign(np.asarray(to_deg, float) - start[rows, ax])
        back, end = np.array(start, float), np.array(start, float)
        back[rows, ax] -= sign * r * r / (2 * acc)
        end[rows, ax] = to_deg + sign * r * r / (2 * acc)
        return back, end

    def sweep_seconds(self, here: np.ndarray, back: np.ndarray, start: np.ndarray, axis: np.ndarray, to_deg: np.ndarray,
                      rate: np.ndarray, frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per row the sweep of :meth:`sweep_ends` (``back``: where it begins) capturing ``frames`` exposures from A, the
        stage coming from ``here`` (n, 3) deg: the time from the sweep's begin to A (move and ramp up, s) and its
        duration (s)."""
        rows, ax = np.arange(len(start)), np.asarray(axis, int)
        r, acc = np.abs(np.asarray(rate, float)), self.accel(ax)
        settle = np.array([self.axes[a].settle_s for a in AXES])[ax]
        lead = self.move_seconds(here, back) + r / acc
        hold = np.maximum(np.abs(np.asarray(to_deg, float) - start[rows, ax]) / r, np.asarray(frames, float) * self.frame_period_s)
        return lead, lead + hold + r / acc + settle

    def sequence(self, stations: list[np.ndarray], points: list[np.ndarray], frames: list[np.ndarray],
                 settle_s: float) -> tuple[list[np.ndarray], float]:
        """Per FOV (in visiting order): a move to its station, then its points (n_f, 3) deg with ``frames``
        each. Returns the start time of each point's first exposure (s from the start) and the total (s)."""
        t, here = 0.0, None
        starts = []
        for station, pts, nf in zip(stations, points, frames):
            if here is not None:
                t += float(self.move_seconds(here[None], station[None])[0])
            path = np.vstack([station[None], pts])
            moves = self.move_seconds(path[:-1], path[1:])
            dwell = settle_s + np.asarray(nf, float) * self.frame_period_s
            end = t + np.cumsum(moves + dwell)
            starts.append(end - np.asarray(nf, float) * self.frame_period_s)
            t, here = float(end[-1]) if len(end) else t, pts[-1] if len(pts) else station
        return starts, t


def stand_timing(stand_path: str | Path, registry: Any = None) -> StandTiming:
    """The timing of a stand file's (first) stage and star sensor, built as the dry run builds it."""
    registry = registry or default_registry()
    spec = load_stand(stand_path, registry)
    if not spec.names_of("stage") or not spec.names_of("sensor"):
        raise UserError("the stand needs a stage and a sensor for a track's time", file=stand_path,
                        hint="name both under devices")
    stage, sensor = spec.names_of("stage")[0], spec.names_of("sensor")[0]
    built = build_stand(spec, 0) if spec.simulated else None
    try:
        if built is not None:
            limits = built.limits(stage)
            kin = kinematics_of(built.of("stage")[stage], limits)
            dev = built.of("sensor")[sensor]
            period = getattr(dev, "frame_period_s", None) or getattr(dev, "exposure_s", DEFAULT_FRAME_PERIOD_S)
        else:
            limits = effective_limits(declared_limits(spec, stage), spec.safety_limits(stage))
            kin = kinematics_of(None, limits)
            period = DEFAULT_FRAME_PERIOD_S
    finally:
        if built is not None:
            built.close()
    return StandTiming(stage, sensor, kin, float(period), limits)


def plan_seconds(procedure: str | Path, stand: str | Path, registry: Any = None) -> float:
    """The dry run's duration (s) of a procedure on a stand (``metrostand run ... --dry-run``)."""
    registry = registry or default_registry()
    prep = prepare(procedure, stand, registry)
    built = build_stand(prep.stand, 0) if prep.stand.simulated else None
    try:
        return check(prep, built).duration_s
    finally:
        if built is not None:
            built.close()
