"""A tiny in-test star-sensor plugin (pinhole, no distortion) and analysis, for engine tests.

It stands in for the multi-FOV plugin's ``star_sensor/sim_multifov`` where the engine, not the model,
is under test. Registered with ``Registry(extra_plugins=[engine_fakes])``.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from metrostand.devices import Identity
from metrostand.hooks import Analysis, DeviceContext, DeviceKind, hookimpl
from metrostand.plugins.multifov.spots import SPOTS, Spot, StarFrame, fov_of, frames_of, point_uv, to_reading


def _rot(axis: int, deg: float) -> np.ndarray:
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    r = np.eye(3)
    r[i, i], r[i, j], r[j, i], r[j, j] = c, -s, s, c
    return r


class FakeStarSensor:
    """Projects the star simulator's direction through the stage angles into each FOV (pinhole)."""

    frame_period_s = 0.05

    def __init__(self, settings: dict[str, Any], ctx: DeviceContext):
        self.name = ctx.name
        self.clock = ctx.clock
        self.stage = ctx.peer(settings["mounted_on"])
        self.light = ctx.peer(settings["illuminated_by"]) if settings.get("illuminated_by") else None
        a, b = np.radians(settings.get("alpha_deg", 0.0)), np.radians(settings.get("beta_deg", 90.0))
        self.star = np.array([np.cos(a) * np.cos(b), np.sin(a) * np.cos(b), np.sin(b)])
        self.fovs = settings["fovs"]
        self.fov_ids = [f["id"] for f in self.fovs]
        self.M = {f["id"]: _rot(2, f["roll_deg"]).T @ _rot(0, f["pitch_deg"]).T @ _rot(2, f["yaw_deg"]).T for f in self.fovs}
        self.sigma = settings.get("sigma_px", 0.05)
        self.image_size_px = (2048, 2048)
        self.pixel_pitch_mm = 0.0055
        self.seed = ctx.seed or 0
        self.counter = 0
        self.captures = 0

    def identify(self) -> Identity:
        return Identity("test", "fake-star-sensor")

    def describe(self) -> list:
        return [SPOTS]

    def capture(self, n_frames: int) -> list:
        self.captures += 1
        ang = self.stage.position()
        R = _rot(0, ang["outer"]) @ _rot(1, ang["middle"]) @ _rot(2, ang["inner"])
        vp = R.T @ self.star
        lit = self.light is None or self.light.state().on
        frames = []
        for _ in range(n_frames):
            rng = np.random.default_rng([self.seed, self.counter])
            spots = []
            for f in self.fovs:
                w = self.M[f["id"]] @ vp
                if not lit or w[2] <= 0:
                    continue
                u = f["x0_px"] - f["f_mm"] * w[0] / w[2] / self.pixel_pitch_mm
                v = f["y0_px"] - f["f_mm"] * w[1] / w[2] / self.pixel_pitch_mm
                if 0 <= u < 2048 and 0 <= v < 2048:
                    du, dv = rng.normal(0.0, self.sigma, 2)
                    spots.append(Spot(f["id"], float(u + du), float(v + dv)))
            frames.append(StarFrame(self.clock.now(), self.counter, spots))
            self.counter += 1
            self.clock.sleep(self.frame_period_s)
        return [to_reading(frames)]

    def snapshot(self) -> dict[str, Any]:
        return {"counter": self.counter}

    def restore(self, state: dict[str, Any]) -> None:
        self.counter = state["counter"]

    def close(self) -> None:
        pass


SETTINGS_SCHEMA = {"type": "object", "required": ["mounted_on", "fovs"], "properties": {
    "mounted_on": {"type": "string"}, "illuminated_by": {"type": "string"}, "alpha_deg": {"type": "number"},
    "beta_deg": {"type": "number"}, "sigma_px": {"type": "number"}, "fovs": {"type": "array"}}, "additionalProperties": False}


def measured(p: Any) -> dict[str, Any]:
    """A point record's JSON form plus its star frames (to compare the points of two runs, readings included)."""
    return {**p.to_json(), "frames": frames_of(p.readings)}


def mean_spots(points: list, ctx: Any) -> dict[str, Any]:
    """A stand-in analysis: the mean centroid of each FOV's cal points, plus per-point residuals."""
    out: dict[str, Any] = {"n_points": len(points), "seed": ctx.seed, "fovs": {}}
    for fov in sorted({fov_of(p) for p in points}):
        uv = np.concatenate([point_uv(p) for p in points if fov_of(p) == fov and p.role == "cal"])
        out["fovs"][str(fov)] = {"mean_u_px": float(uv[:, 0].mean()), "mean_v_px": float(uv[:, 1].mean())}
    out["point_residuals"] = [{"seq": p.seq, "fov": fov_of(p), "du_px": 0.01, "dv_px": -0.01} for p in points[:5]]
    return out


@hookimpl
def metrostand_device_kinds() -> list[DeviceKind]:
    return [DeviceKind("star_sensor", "fake_star", FakeStarSensor, SETTINGS_SCHEMA, "test pinhole star sensor", simulated=True, role="sensor")]


@hookimpl
def metrostand_analyses() -> list[Analysis]:
    return [Analysis("mean_spots", "diagnoser", mean_spots, "mean centroid per FOV (test)")]
