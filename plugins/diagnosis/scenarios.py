"""Simulated data sets with hidden catalogue effects, and the track options that reveal them (issue 5 item 4).

A thin layer over the multifov simulator (:func:`~metrostand.plugins.multifov.simulate.simulate_dataset`,
the one simulator and track generator, :mod:`~metrostand.plugins.multifov.track`): a built-in sensor, the
hidden effects as :class:`Effect` objects or settings mappings, and what a diagnosis sees (points averaged
per point with the σ of the mean) beside the truth.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from metrostand.plugins.multifov import protocols
from metrostand.plugins.multifov.model import Effect, Geometry, MultiFovModel, Observations
from metrostand.plugins.multifov.simulate import build_effects
from metrostand.plugins.multifov.simulate import simulate_dataset, truth_model
from metrostand.plugins.multifov.track import TrackOptions

__all__ = ["Scenario", "TrackOptions", "simulate"]


@dataclass
class Scenario:
    """A simulated data set: what a diagnosis sees (geometry, nominal start, observations) and the truth."""

    geometry: Geometry
    nominal: dict[str, Any]  # the descriptor's nominal blocks (file units)
    nominal_values: dict[int, dict[str, float]]  # per FOV, model units: the start of a fit
    truth_model: MultiFovModel
    p_true: np.ndarray
    obs: Observations  # per point, averaged, with sigma_px of the mean
    sigma_px: float
    effects: list[Effect] = field(default_factory=list)
    frames: Observations | None = None  # per frame, when asked for


def simulate(geometry_name: str = "paper3", effects: Sequence[Effect | dict[str, Any]] = (), *,
             track_options: TrackOptions | None = None, sigma_px: float = 0.05, seed: int = 0,
             with_frames: bool = False, known_sigma: bool = True) -> Scenario:
    """A simulated data set of a built-in sensor (``paper3``, ``dual``) with hidden effects.

    Frames are simulated one by one (time-dependent and per-frame effects act per frame) and averaged
    per point; without ``with_frames`` only the averages are kept. ``known_sigma`` False leaves the
    descriptor's ``centroid_sigma_px`` out (the diagnosis then estimates it from the frame scatter);
    the points carry the σ of their mean either way.
    """
    nominal, truth = protocols.builtin(geometry_name)
    effs = build_effects(effects)
    ds = simulate_dataset(nominal, truth, track_options, seed=seed, sigma_px=sigma_px, effects=effs)
    geometry = ds.geometry()
    model, p = truth_model(geometry, truth, effs)
    pts = ds.points()
    pts.sigma_px = sigma_px / np.sqrt(np.bincount(ds.point_index()[1]).astype(float))
    frames = None
    if with_frames:
        fr = ds.frames
        frames = Observations(fr.fov, fr.angles_deg, fr.t_s, fr.uv_px, np.full(len(fr), sigma_px), fr.point, fr.test,
                              pts.t0_fov)
    if not known_sigma:
        nominal.pop("centroid_sigma_px", None)
    return Scenario(geometry, nominal, ds.nominal_values(), model, p, pts, sigma_px, effs, frames)
