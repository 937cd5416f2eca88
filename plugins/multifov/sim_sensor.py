"""``star_sensor/sim_multifov``: a simulated multi-FOV star sensor on a (simulated) turntable.

It looks at the star simulator through the stage's *true* angles with the shared model (one model for
simulation and fit) and a hidden truth, plus any catalogue effects built through the registry. Each
frame's noise depends only on (seed, frame counter, FOV), so a resumed run reproduces an uninterrupted
one. Angles in settings are degrees (file units); see :mod:`.protocols` for the truth keys.

Smear: while the stage moves during an exposure (a rate segment), the spot is the time average of the
star's image over the exposure: the centroid is the mean of the model's centroids at ``SMEAR_SAMPLES``
instants (midpoints of equal slices of the exposure) of the stage's true angles. For motion at constant
rate it equals the centroid at the exposure's mid-time angles to second order in the smear
(tests/test_multifov_sensor.py), so a fit may use the mid-exposure angles. At rest the exposure is one
evaluation, as before.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from metrostand.devices import Identity
from metrostand.hooks import DeviceContext

from .model import Observations
from .protocols import builtin
from .simulate import build_effects, frame_noise, geometry_of, truth_model, visible
from .spots import SPOTS, Spot, StarFrame, to_reading

SMEAR_SAMPLES = 9

_NUM = {"type": "number"}
_FOV = {"type": "object", "required": ["id"], "properties": {"id": {"type": "integer"}}}
SETTINGS_SCHEMA: dict[str, Any] = {
    "type": "object",
    "additionalProperties": False,
    "required": ["mounted_on"],
    "properties": {
        "builtin": {"enum": ["paper3", "dual"], "description": "defaults for everything below (default paper3)"},
        "pixel_pitch_mm": _NUM,
        "image_size_px": {"type": "array", "items": {"type": "integer"}, "minItems": 2, "maxItems": 2},
        "fov_ids": {"type": "array", "items": {"type": "integer"}},
        "truth": {"type": "object", "properties": {
            "alpha_deg": _NUM, "beta_deg": _NUM, "phi_x_deg": _NUM, "phi_y_deg": _NUM, "phi_z_deg": _NUM,
            "fovs": {"type": "array", "items": _FOV}}},
        "effects": {"type": "array", "items": {"type": "object", "required": ["id"], "properties": {"id": {"type": "string"}}}},
        "centroid_sigma_px": {"type": "number", "minimum": 0},
        "exposure_s": {"type": "number", "exclusiveMinimum": 0},
        "seed": {"type": "integer"},
        "mounted_on": {"type": "string"},
        "illuminated_by": {"type": "string"},
        "serial": {"type": "string"},
    },
}


def default_serial(settings: dict[str, Any]) -> str:
    """``SIM-MFOV-`` and 8 hex digits of the hidden sensor (``builtin``, ``truth``, ``effects``, ``fov_ids``, pixel
    pitch, image size): simulated sensors of different truths never share a serial when the stand names none."""
    import hashlib
    import json

    hidden = {k: settings.get(k) for k in ("builtin", "truth", "effects", "fov_ids", "pixel_pitch_mm", "image_size_px")}
    return "SIM-MFOV-" + hashlib.sha256(json.dumps(hidden, sort_keys=True).encode()).hexdigest()[:8].upper()


class SimMultiFovSensor:
    """A star sensor (``spots`` readings; ``Checkpointable``) simulated with the shared model."""

    def __init__(self, name: str, settings: dict[str, Any], clock: Any, stage: Any, light: Any, seed: int,
                 registry: Any = None):
        nominal, truth = builtin(settings.get("builtin", "paper3"))
        truth.update(settings.get("truth", {}))
        sensor = nominal["sensor"]
        sensor["pixel_pitch_mm"] = settings.get("pixel_pitch_mm", sensor["pixel_pitch_mm"])
        sensor["image_size_px"] = settings.get("image_size_px", sensor["image_size_px"])
        ids = settings.get("fov_ids", [f["id"] for f in truth["fovs"]])
        sensor["fovs"] = [{"id": i} for i in ids]
        truth["fovs"] = [f for f in truth["fovs"] if f["id"] in ids]
        self.name, self.clock, self.stage, self.light = name, clock, stage, light
        self.fov_ids = tuple(int(i) for i in ids)
        self.image_size_px = tuple(int(x) for x in sensor["image_size_px"])
        self.pixel_pitch_mm = float(sensor["pixel_pitch_mm"])
        self.sigma = float(settings.get("centroid_sigma_px", nominal["centroid_sigma_px"]))
        self.exposure_s = float(settings.get("exposure_s", 0.1))
        self.seed = int(settings.get("seed", seed or 0))
        self.serial = str(settings.get("serial") or default_serial(settings))
        self.effects = build_effects(settings.get("effects", []), registry)
        self.model, self.p = truth_model(geometry_of(nominal), truth, self.effects)
        self.counter = 0
        self.t0_fov: dict[int, float] = {}

    def identify(self) -> Identity:
        return Identity("metrostand", "sim-multifov-star-sensor", self.serial, "sim")

    def _true_angles(self) -> np.ndarray:
        """The stage's true angles (deg): ``true_position()`` if it has one, else its kinematics, else its report."""
        fn = getattr(self.stage, "true_position", None)
        if fn is not None:
            pos = fn()
        elif hasattr(self.stage, "kinematics"):
            now = self.clock.now()
            pos = {a: k.true_position(now) for a, k in self.stage.kinematics.items()}
        else:
            pos = self.stage.position()
        return np.array([pos["outer"], pos["middle"], pos["inner"]], float)

    def _exposure_angles(self, t: np.ndarray) -> np.ndarray | None:
        """True angles (n, SMEAR_SAMPLES, 3) deg during the exposures starting at ``t`` (from the stage's kinematics),
        or None when the stage does not move during them (or its kinematics are unknown)."""
        kin = getattr(self.stage, "kinematics", None)
        if not kin or getattr(self.stage, "true_position", None) is not None:
            return None
        ts = t[:, None] + self.exposure_s * (np.arange(SMEAR_SAMPLES) + 0.5) / SMEAR_SAMPLES
        ang = np.stack([np.vectorize(kin[a].true_position)(ts) for a in ("outer", "middle", "inner")], -1)
        return None if np.all(ang == ang[:1, :1]) else ang

    def _centroids(self, fov: np.ndarray, t: np.ndarray, t0: dict[int, float]) -> tuple[np.ndarray, Observations]:
        """Centroids (rows FOV-major, frames starting at ``t``) and the observations at the exposures' start angles."""
        k, n = len(self.fov_ids), len(t)
        tt = np.tile(t, k)
        smear = self._exposure_angles(t)
        if smear is None:
            obs = Observations(fov, np.broadcast_to(self._true_angles(), (len(fov), 3)), tt, t0_fov=t0)
            return self.model.predict(self.p, obs)[0], obs
        m = SMEAR_SAMPLES
        ang = np.tile(smear, (k, 1, 1)).reshape(-1, 3)  # (k·n·m, 3): FOV-major, then frame, then instant
        ts = (tt[:, None] + self.exposure_s * (np.arange(m) + 0.5) / m).ravel()
        sub = Observations(np.repeat(fov, m), ang, ts, t0_fov=t0)
        uv = self.model.predict(self.p, sub)[0].reshape(k * n, m, 2).mean(axis=1)
        return uv, Observations(fov, np.tile(smear[:, 0], (k, 1)), tt, t0_fov=t0)

    def describe(self) -> list:
        return [SPOTS]

    def capture(self, n_frames: int) -> list:
        """``n_frames`` consecutive exposures; spots for every FOV whose image holds the star (none when dark)."""
        t_start = self.clock.now()
        t = t_start + self.exposure_s * np.arange(n_frames)
        counters = self.counter + np.arange(n_frames)
        lit = self.light is None or self.light.state().on and self.light.state().level > 0
        frames = [StarFrame(t_s=float(ti), counter=int(c)) for ti, c in zip(t, counters)]
        if lit and n_frames:
            k = len(self.fov_ids)
            fov = np.repeat(np.array(self.fov_ids), n_frames)  # FOV-major rows
            tt = np.tile(t, k)
            t0 = {f: self.t0_fov.get(f, t_start) for f in self.fov_ids}
            uv, obs = self._centroids(fov, t, t0)
            uv = uv + self.sigma * frame_noise(self.seed, np.tile(counters, k), np.repeat(np.arange(k), n_frames))
            seen = visible(self.model, self.p, obs, uv)
            for row in np.flatnonzero(seen):
                f = int(fov[row])
                self.t0_fov.setdefault(f, float(tt[row]))
                frames[row % n_frames].spots.append(Spot(f, float(uv[row, 0]), float(uv[row, 1]), self.sigma))
        self.counter += n_frames
        self.clock.sleep(self.exposure_s * n_frames)
        return [to_reading(frames)]

    def snapshot(self) -> dict[str, Any]:
        return {"counter": self.counter, "t0_fov": {str(k): v for k, v in self.t0_fov.items()}}

    def restore(self, state: dict[str, Any]) -> None:
        self.counter = int(state["counter"])
        self.t0_fov = {int(k): float(v) for k, v in state.get("t0_fov", {}).items()}

    def close(self) -> None:
        pass


def make_sensor(settings: dict[str, Any], ctx: DeviceContext) -> SimMultiFovSensor:
    stage = ctx.peer(settings["mounted_on"])
    light = ctx.peer(settings["illuminated_by"]) if settings.get("illuminated_by") else None
    return SimMultiFovSensor(ctx.name, settings, ctx.clock, stage, light, ctx.seed or 0)
