"""Simulated data: the truth model, reproducible centroid noise, and whole ``multifov-dataset/1`` data sets.

Noise is a counter-based stream: the normal deviates of frame ``counter``, FOV slot ``j`` depend only on
``(seed, counter, j)`` (SplitMix64 hashing, Box–Muller), so a run resumed at any frame reproduces an
uninterrupted one bit for bit, whatever the batch sizes.
"""
from __future__ import annotations

from dataclasses import asdict, replace
from typing import Any, Sequence

import numpy as np

from metrostand.errors import UserError

from .dataset import Dataset, Frames
from .model import Effect, Geometry, MultiFovModel, Observations
from .protocols import truth_fov_values
from .track import Track, TrackOptions, plan
from . import rotations as rz

_M1, _M2, _GOLD = np.uint64(0xBF58476D1CE4E5B9), np.uint64(0x94D049BB133111EB), np.uint64(0x9E3779B97F4A7C15)


def _splitmix(x: np.ndarray) -> np.ndarray:
    x = x + _GOLD
    x = (x ^ (x >> np.uint64(30))) * _M1
    x = (x ^ (x >> np.uint64(27))) * _M2
    return x ^ (x >> np.uint64(31))


def frame_noise(seed: int, counter: np.ndarray, slot: np.ndarray) -> np.ndarray:
    """Standard normal deviates (n, 2) for frames ``counter`` and FOV slots ``slot`` (arrays of equal length)."""
    with np.errstate(over="ignore"):
        base = _splitmix(np.uint64(seed & 0xFFFFFFFFFFFFFFFF) ^ _splitmix(np.asarray(counter, np.uint64) * np.uint64(64)
                                                                          + np.asarray(slot, np.uint64)))
        h1, h2 = _splitmix(base), _splitmix(base ^ _GOLD)
    u1 = ((h1 >> np.uint64(11)).astype(float) + 0.5) / 2.0 ** 53
    u2 = (h2 >> np.uint64(11)).astype(float) / 2.0 ** 53
    r = np.sqrt(-2.0 * np.log(u1))
    return np.column_stack([r * np.cos(2 * np.pi * u2), r * np.sin(2 * np.pi * u2)])


def geometry_of(nominal: dict[str, Any]) -> Geometry:
    """The Geometry of a nominal block (reference star = nominal star)."""
    sensor = nominal["sensor"]
    axes = nominal.get("turntable", {}).get("axes") or {"outer": [1, 0, 0], "middle": [0, 1, 0], "inner": [0, 0, 1]}
    star = nominal.get("star_simulator", {"alpha_deg": 0.0, "beta_deg": 90.0})
    return Geometry(float(sensor["pixel_pitch_mm"]), tuple(sensor["image_size_px"]), tuple(int(f["id"]) for f in sensor["fovs"]),
                    np.array([axes["outer"], axes["middle"], axes["inner"]], float),
                    rz.star_vector(np.deg2rad(star["alpha_deg"]), np.deg2rad(star["beta_deg"])))


def truth_model(geometry: Geometry, truth: dict[str, Any], effects: Sequence[Effect] = (),
                effect_values: dict[str, float] | None = None) -> tuple[MultiFovModel, np.ndarray]:
    """The model and full true parameter vector of a truth dict (file units), the effects' own injection
    values (``inject(layout, p)`` of catalogue effects) and ``effect_values`` by layout key."""
    model = MultiFovModel(geometry, effects)
    fovs = truth_fov_values(truth)
    p = model.vector(np.deg2rad(truth["alpha_deg"]), np.deg2rad(truth["beta_deg"]), fovs)
    for e in effects:
        inject = getattr(e, "inject", None)
        if inject is not None:
            p = inject(model.layout, p)
    for k, v in (effect_values or {}).items():
        p[model.layout.index[k]] = v
    return model, p


def visible(model: MultiFovModel, p: np.ndarray, obs: Observations, uv: np.ndarray) -> np.ndarray:
    """True where the star is in front of the FOV and its centroid inside the image."""
    w, h = model.geometry.image_size_px
    front = np.ones(len(obs), bool)
    star = model.star_direction(p)
    from .calibration import table_vectors

    vp = table_vectors(model, obs.angles_deg, star)
    for fid in np.unique(obs.fov):
        sel = obs.fov == fid
        front[sel] = (vp[sel] @ model.fov_rotation(p, int(fid)).T)[:, 2] > 0
    return front & (uv[:, 0] >= 0) & (uv[:, 0] <= w) & (uv[:, 1] >= 0) & (uv[:, 1] <= h)


def simulate_dataset(nominal: dict[str, Any], truth: dict[str, Any], track: TrackOptions | None = None, *, seed: int = 0,
                     sigma_px: float | None = None, effects: Sequence[Effect] = (),
                     effect_values: dict[str, float] | None = None, name: str = "simulated",
                     points: Track | None = None, **track_fields: Any) -> Dataset:
    """Frames of every point of a :mod:`.track` (default: the paper's protocol) seen by the truth model.

    ``track_fields`` override fields of ``track`` (``frames_per_point=10, step_deg=1.0, fovs=(1, 2)`` ...);
    ``points`` replaces the planned track by a given one (a designed track with its lab times).
    Centroid noise: ``sigma_px`` (default the nominal block's ``centroid_sigma_px``) times
    :func:`frame_noise` of (seed, frame counter, FOV slot); frames whose star leaves the image are dropped.
    """
    opt = replace(track or TrackOptions(), **track_fields)
    geometry = geometry_of(nominal)
    model, p = truth_model(geometry, truth, effects, effect_values)
    tr = points if points is not None else plan(nominal, opt, seed)
    obs = tr.frames()
    n_fr = tr.frame_t.shape[1]
    sigma = nominal.get("centroid_sigma_px", 0.0) if sigma_px is None else sigma_px
    uv, _ = model.predict(p, obs)
    slot = np.searchsorted(np.array(geometry.fov_ids), obs.fov)
    uv = uv + (sigma or 0.0) * frame_noise(seed, np.arange(len(obs)), slot)
    keep = visible(model, p, obs, uv)
    frame = np.tile(np.arange(n_fr), len(tr.fov))
    frames = Frames(obs.fov[keep], obs.point[keep], frame[keep], obs.t_s[keep], obs.angles_deg[keep], uv[keep], obs.test[keep])
    nom = dict(nominal)
    if sigma_px is not None:
        nom["centroid_sigma_px"] = sigma_px or None
    described = {"given": len(tr.fov)} if points is not None else {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(opt).items()}
    sim = {"truth": truth, "seed": seed, "track": described,
           "effects": [e.describe() for e in effects], "effect_values": dict(effect_values or {})}
    return Dataset.from_nominal(nom, frames, name, simulation=sim)


def build_effects(entries: Sequence[dict[str, Any] | Effect], registry: Any = None) -> list[Effect]:
    """Catalogue effects from ``[{id, ...settings and values}]`` through the registry's model extensions
    (:class:`Effect` objects pass through)."""
    if all(isinstance(e, Effect) for e in entries):
        return list(entries)  # type: ignore[arg-type]
    if registry is None:
        from metrostand.registry import default_registry

        registry = default_registry()
    return [e if isinstance(e, Effect) else _build_effect(e, registry) for e in entries]


def _build_effect(entry: dict[str, Any], registry: Any) -> Effect:
    """One catalogue effect; an unknown id, setting or a bad value is a :class:`UserError` naming the effect."""
    try:
        return registry.model_extension(entry["id"]).factory(**{k: v for k, v in entry.items() if k != "id"})
    except (LookupError, ValueError, TypeError) as exc:
        raise UserError(str(exc), hint="'metrostand simulate --help' lists every effect with its parameters and units") from None


def dataset_truth(ds: Dataset) -> tuple[MultiFovModel, np.ndarray] | None:
    """The truth model and parameters of a simulated data set (its ``simulation`` block), else None."""
    sim = ds.extra.get("simulation") or {}
    if "truth" not in sim:
        return None
    effects = build_effects([{"id": e["id"], **e.get("settings", {}), **e.get("values", {})} for e in sim.get("effects", [])])
    return truth_model(ds.geometry(), sim["truth"], effects, sim.get("effect_values"))


def effects_help(extensions: dict[str, Any]) -> str:
    """``--effect`` help: every registered effect id, its parameters with units (per FOV or global) and settings."""
    lines = ["effects for --effect ID:NAME=VALUE,NAME[FOV]=VALUE,... (from the installed model extensions):"]
    for eid, ext in sorted(extensions.items()):
        cls = ext.factory
        params = [f"{p.name} ({p.unit})" for p in getattr(cls, "global_params", ())]
        params += [f"{p.name}[FOV] ({p.unit})" for p in getattr(cls, "fov_params", ())]
        settings = list(getattr(cls, "settings_names", ()))
        lines.append(f"  {eid}: {ext.description}")
        lines.append(f"      parameters: {', '.join(params) or 'none'}"
                     + (f"; settings: {', '.join(settings)}" if settings else ""))
    return "\n".join(lines)
