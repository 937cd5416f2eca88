"""IMU samples from the table's motion: what a simulated or emulated IMU on the turntable outputs.

Given the table's true state at the sample times (:class:`TableTrack`: axis angles in deg, rates in deg/s,
accelerations in deg/s², axes outer, middle, inner), :class:`ImuSource` returns the outputs of the one
measurement model (:mod:`.model`, imu.md sections 2–4) with a hidden truth (the 24 base parameters and any
catalogue effects) plus the noise of :class:`.simulate.Noise` (white, bias instability, random walk), whose
state carries over from one block of samples to the next. Every effect goes through the model as the fit
sees it (``time_offset`` too: first order, u + dt·u̇; docs/spec-notes.md on what the exact form would add).
Outputs: acc in m/s², gyr in rad/s, B frame (n, 3) each.

:func:`track_of` samples a stage: one with ``kinematics`` (``{axis: AxisKinematics}``, the simulated
turntable and the emulators of core/kinematics.py) exactly at every sample time, any other stage as its
reported angles and rates at the block's start (at rest or at constant rate during a capture).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

from .effects import EFFECTS
from .model import BASE_NAMES, ImuModel, table_rows
from .simulate import Noise, SITE, noise_state, true_parameters
from metrostand.plugins.multifov.rotations import fov_rotation

AXES = ("outer", "middle", "inner")
UNSUPPORTED = {"segment_orientation": "a table with encoders knows its positions (hand-held sessions only)",
               "outliers": "a mode of the fit, not a property of the sensor"}
_H_S = 1e-4  # s, step of the central difference of the axis rate that gives its acceleration on ramps


@dataclass
class TableTrack:
    """The table's true state at ``n`` sample times: angles (n, 3) deg, rates (n, 3) deg/s, accelerations
    (n, 3) deg/s², columns outer, middle, inner."""

    angles_deg: np.ndarray
    rates_dps: np.ndarray
    accel_dps2: np.ndarray


def axis_track(kin: Any, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(angle deg, rate deg/s, acceleration deg/s²) of one :class:`~metrostand.kinematics.AxisKinematics` at
    times ``t`` (s, sorted), assuming no command during them (a capture). At rest or at a constant rate the
    track is linear in t (closed form); on a ramp or a move every sample is evaluated."""
    v0 = kin.velocity(float(t[0]))
    steady = not kin.moving(float(t[0])) or (kin.commanded_rate_deg_s == v0 and kin.velocity(float(t[-1])) == v0)
    if steady:
        return kin.true_position(float(t[0])) + v0 * (t - t[0]), np.full(len(t), v0), np.zeros(len(t))
    p = np.fromiter((kin.true_position(x) for x in t.tolist()), float, len(t))
    v = np.fromiter((kin.velocity(x) for x in t.tolist()), float, len(t))
    a = np.fromiter(((kin.velocity(x + _H_S) - kin.velocity(x - _H_S)) / (2 * _H_S) for x in t.tolist()), float, len(t))
    return p, v, a


def track_of(stage: Any, t: np.ndarray) -> TableTrack:
    """The stage's true state at times ``t`` (s of the stand clock); axes it lacks are at 0."""
    n = len(t)
    out = np.zeros((3, n, 3))
    kin = getattr(stage, "kinematics", None)
    if kin is not None:
        for j, axis in enumerate(AXES):
            if axis in kin:
                out[:, :, j] = axis_track(kin[axis], t)
        return TableTrack(*out)
    pos = stage.position()
    rate = stage.rate() if hasattr(stage, "rate") else {}
    for j, axis in enumerate(AXES):
        out[0, :, j] = pos.get(axis, 0.0) + rate.get(axis, 0.0) * (t - t[0])
        out[1, :, j] = rate.get(axis, 0.0)
    return TableTrack(*out)


def _noise(spec: Mapping[str, Any] | None, white: float) -> Noise:
    s = dict(spec or {})
    return Noise(float(s.get("white", white)), float(s.get("instability", 0.0)), float(s.get("tau_s", 100.0)),
                 float(s.get("random_walk", 0.0)))


@dataclass
class ImuSource:
    """The hidden truth of one IMU and its noise state.

    ``truth``: base parameters by the spec's names (missing: scale 1, others 0); ``effects``: catalogue
    effects ``[{id, name: value, ...}]`` (missing values 0); ``noise``: ``{acc: {white, instability, tau_s,
    random_walk}, gyr: {...}}`` SI per sample (defaults: white 0.005 m/s², 2e-4 rad/s); ``site`` as imu.md
    section 1 (default :data:`.simulate.SITE`); ``axes`` (3, 3) the table's axes in T (rows outer, middle,
    inner); ``mount`` M_P^B (3, 3); ``rate_hz`` the sample rate.
    """

    truth: Mapping[str, float] = field(default_factory=dict)
    effects: Sequence[Mapping[str, Any]] = ()
    noise: Mapping[str, Any] = field(default_factory=dict)
    site: Mapping[str, Any] = field(default_factory=lambda: dict(SITE))
    axes: np.ndarray = field(default_factory=lambda: np.eye(3))
    mount: np.ndarray = field(default_factory=lambda: np.eye(3))
    rate_hz: float = 200.0

    def __post_init__(self) -> None:
        for spec in self.effects:
            if spec.get("id") in UNSUPPORTED:
                raise ValueError(f"effect {spec['id']!r} cannot be hidden in a sensor: {UNSUPPORTED[spec['id']]}")
            if spec.get("id") not in EFFECTS:
                raise ValueError(f"unknown IMU effect {spec.get('id')!r} (known: {', '.join(sorted(EFFECTS))})")
        unknown = sorted(set(self.truth) - set(BASE_NAMES))
        if unknown:
            raise ValueError(f"truth: {', '.join(unknown)} not base parameters (imu.md section 3: acc.s_x … gyr.b_z)")
        self._specs = [dict(e) for e in self.effects]
        self._model = ImuModel([EFFECTS[e["id"]]() for e in self._specs])
        self._noise = (_noise(self.noise.get("acc"), 0.005), _noise(self.noise.get("gyr"), 2e-4))
        self.state = noise_state()

    @property
    def noise_models(self) -> tuple[Noise, Noise]:
        """The noise :meth:`outputs` adds, per triad (acc m/s², gyr rad/s per sample), from ``noise`` and its defaults."""
        return self._noise

    @property
    def sigma(self) -> tuple[float, float]:
        """White noise per sample (acc m/s², gyr rad/s)."""
        return self._noise[0].white, self._noise[1].white

    def base_truth(self) -> dict[str, float]:
        """Every base parameter's true value, in :data:`BASE_NAMES` order (missing in ``truth``: scale 1, others 0)."""
        return {k: float(self.truth.get(k, 1.0 if ".s_" in k else 0.0)) for k in BASE_NAMES}

    def _vector(self, rows: Any) -> np.ndarray:
        p = list(self.base_truth().values())
        for eff, spec in zip(self._model.effects, self._specs):
            unknown = sorted(set(spec) - {"id"} - set(eff.names(rows)))
            if unknown:
                raise ValueError(f"effect {eff.id}: no parameter {', '.join(unknown)} (has {', '.join(eff.names(rows))})")
            p += [float(spec.get(n, 0.0)) for n in eff.names(rows)]
        return np.asarray(p)

    def outputs(self, track: TableTrack, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """(acc (n, 3) m/s², gyr (n, 3) rad/s) for the table's state at the samples; advances the noise state."""
        n = len(track.angles_deg)
        rows = table_rows(np.deg2rad(track.angles_deg), np.deg2rad(track.rates_dps), np.deg2rad(track.accel_dps2),
                          np.asarray(self.axes, float), dict(self.site), np.asarray(self.mount, float),
                          static=np.zeros(n, bool), segment=np.zeros(n, dtype="<U1"), use=np.ones((n, 2), bool),
                          test=np.zeros(n, bool))
        y = self._model.predict(self._vector(rows), rows)[0]
        for k, noise in enumerate(self._noise):
            y[:, 3 * k: 3 * k + 3] += noise.series(n, self.rate_hz, rng, self.state, k)
        return y[:, :3], y[:, 3:]

    def sample(self, stage: Any, t: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`outputs` of a stage's motion at sample times ``t`` (s of the stand clock)."""
        return self.outputs(track_of(stage, np.asarray(t, float)), rng)


def source_from_settings(settings: Mapping[str, Any]) -> ImuSource:
    """An :class:`ImuSource` from a device's settings (``truth``, ``truth_seed``: a random realistic truth
    (:func:`.simulate.true_parameters`) that ``truth`` entries override, ``effects``, ``noise``, ``site``,
    ``axes`` ``{outer, middle, inner}``, ``mount_deg`` z-x-z, ``rate_hz``)."""

    truth: dict[str, float] = {}
    if settings.get("truth_seed") is not None:
        truth = true_parameters(np.random.default_rng(int(settings["truth_seed"])))
    truth.update({k: float(v) for k, v in (settings.get("truth") or {}).items()})
    axes = settings.get("axes")
    return ImuSource(truth, list(settings.get("effects") or []), dict(settings.get("noise") or {}),
                     {**SITE, **(settings.get("site") or {})},
                     np.eye(3) if axes is None else np.array([axes[a] for a in AXES], float),
                     fov_rotation(*np.deg2rad(settings.get("mount_deg") or [0.0, 0.0, 0.0]))[0],
                     float(settings.get("rate_hz", 200.0)))


__all__ = ["ImuSource", "TableTrack", "axis_track", "track_of", "source_from_settings"]
