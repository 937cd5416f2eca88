"""What the emulated star sensor sees: one injected callable ``scene(t_s) -> list[Spot]``.

:func:`multifov_scene` builds it from the multi-FOV model (``metrostand.plugins.multifov.model``): the
star seen through each FOV at the table's current true angles (from ``angles()``, deg), with Gaussian
centroid noise; a FOV whose image does not contain the star reports nothing.
"""
from __future__ import annotations

import math
from typing import Any, Callable, Mapping

import numpy as np

from metrostand.devices import Spot

Scene = Callable[[float], list[Spot]]


def multifov_scene(settings: Mapping[str, Any], angles: Callable[[], Mapping[str, float]], seed: int | None = None) -> Scene:
    """``settings``: pixel_pitch_mm, image_size_px, fovs (list of {id, yaw_deg, pitch_deg, roll_deg, f_mm,
    x0_px, y0_px, q1, q2, p1, p2}), star {alpha_deg, beta_deg}, centroid_sigma_px."""
    from metrostand.plugins.multifov import rotations as rz
    from metrostand.plugins.multifov.model import Geometry, MultiFovModel, Observations

    fovs = list(settings["fovs"])
    size = tuple(settings.get("image_size_px", (2048, 2048)))
    geo = Geometry(float(settings.get("pixel_pitch_mm", 0.0055)), size, tuple(f["id"] for f in fovs))
    model = MultiFovModel(geo)
    rad = math.radians
    values = {f["id"]: {"yaw": rad(f.get("yaw_deg", 0.0)), "pitch": rad(f.get("pitch_deg", 0.0)), "roll": rad(f.get("roll_deg", 0.0)),
                        "f": f.get("f_mm", 64.4), "x0": f.get("x0_px", size[0] / 2), "y0": f.get("y0_px", size[1] / 2),
                        **{k: f[k] for k in ("q1", "q2", "p1", "p2") if k in f}} for f in fovs}
    star = settings.get("star", {"alpha_deg": 0.0, "beta_deg": 90.0})
    p = model.vector(rad(star["alpha_deg"]), rad(star["beta_deg"]), values)
    sigma = float(settings.get("centroid_sigma_px", 0.05))
    rng = np.random.default_rng(seed)
    ids = np.array(geo.fov_ids)
    boresight = {fid: model.fov_rotation(p, fid)[2] for fid in geo.fov_ids}  # +z of S_i in P
    v_star = model.star_direction(p)

    def scene(t_s: float) -> list[Spot]:
        a = angles()
        theta = np.array([a.get("outer", 0.0), a.get("middle", 0.0), a.get("inner", 0.0)])
        obs = Observations(ids, np.tile(theta, (len(ids), 1)), np.full(len(ids), t_s))
        uv, _ = model.predict(p, obs)
        uv = uv + rng.normal(0.0, sigma, uv.shape)
        t = np.radians(theta)
        R = rz.rot(geo.axes[0], t[0]) @ rz.rot(geo.axes[1], t[1]) @ rz.rot(geo.axes[2], t[2])
        v_p = R.T @ v_star
        out = []
        for fid, (u, v) in zip(ids, uv):
            if boresight[int(fid)] @ v_p > 0 and 0 <= u < size[0] and 0 <= v < size[1]:
                out.append(Spot(int(fid), float(u), float(v), sigma_px=sigma, flux=1.0))
        return out

    return scene

