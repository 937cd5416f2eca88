"""What the emulated star sensor sees: one injected callable ``scene(t_s, counter) -> list[Spot]``.

:func:`multifov_scene` builds it from the multi-FOV model exactly as the simulated sensor
(``star_sensor/sim_multifov``) does: the same truth settings (``builtin``, ``truth``, ``fov_ids``,
``pixel_pitch_mm``, ``image_size_px``, ``centroid_sigma_px``), the same truth model, and the same
counter-based noise: the centroid noise of frame ``counter`` in FOV slot ``j`` depends only on
``(seed, counter & INDEX_MASK, j)``; a driver that numbers its captures' frames (``sync``) makes that the
seed and the frame's index in the run, whatever the timing. The star is seen at the table's current true angles (``angles()``, deg) while
``lit()`` says the star simulator shines; a FOV whose image does not hold the star reports nothing.
"""
from __future__ import annotations

from typing import Any, Callable, Mapping

import numpy as np

from metrostand.plugins.multifov.spots import Spot
from metrostand.transport.frame_stream import INDEX_MASK  # the frame index in a counter (the top bit: which capture)

Scene = Callable[[float, int], list[Spot]]


def scene_truth(settings: Mapping[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """(nominal block, truth) of scene settings: sim_multifov's keys, or a telemetry ``sensor`` block
    (its ``fovs`` and ``star`` are then the truth)."""
    from metrostand.plugins.multifov.protocols import builtin

    nominal, truth = builtin(settings.get("builtin", "paper3"))
    if "fovs" in settings:
        star = settings.get("star", {"alpha_deg": 0.0, "beta_deg": 90.0})
        truth = {"alpha_deg": star["alpha_deg"], "beta_deg": star["beta_deg"], "fovs": list(settings["fovs"])}
    truth.update(settings.get("truth", {}))
    ids = settings.get("fov_ids", [f["id"] for f in truth["fovs"]])
    sensor = nominal["sensor"]
    sensor["pixel_pitch_mm"] = settings.get("pixel_pitch_mm", sensor["pixel_pitch_mm"])
    sensor["image_size_px"] = settings.get("image_size_px", sensor["image_size_px"])
    sensor["fovs"] = [{"id": i} for i in ids]
    truth["fovs"] = [f for f in truth["fovs"] if f["id"] in ids]
    nominal["centroid_sigma_px"] = settings.get("centroid_sigma_px", nominal["centroid_sigma_px"])
    return nominal, truth


def multifov_scene(settings: Mapping[str, Any], angles: Callable[[], Mapping[str, float]], seed: int | None = None,
                   lit: Callable[[], bool] = lambda: True) -> Scene:
    from metrostand.plugins.multifov.model import Observations
    from metrostand.plugins.multifov.simulate import frame_noise, geometry_of, truth_model, visible

    nominal, truth = scene_truth(settings)
    if "fovs" in settings:  # a telemetry sensor block: the FOV angles are the model's own (no install error)
        from metrostand.plugins.multifov.model import MultiFovModel
        from metrostand.plugins.multifov.protocols import fov_values

        model = MultiFovModel(geometry_of(nominal))
        w, h = nominal["sensor"]["image_size_px"]
        p = model.vector(np.radians(truth["alpha_deg"]), np.radians(truth["beta_deg"]),
                         {int(f["id"]): {"x0": w / 2, "y0": h / 2, **fov_values(f)} for f in truth["fovs"]})
    else:
        from metrostand.plugins.multifov.simulate import build_effects

        model, p = truth_model(geometry_of(nominal), truth, build_effects(settings.get("effects", [])))
    sigma = float(nominal["centroid_sigma_px"])
    seed = int(settings.get("seed", seed or 0))
    fov = np.array([f["id"] for f in nominal["sensor"]["fovs"]])
    slots = np.arange(len(fov))
    cache: dict[tuple, tuple[Any, np.ndarray]] = {}

    def clean(theta: tuple[float, float, float]) -> tuple[Any, np.ndarray]:
        """Observations and noiseless centroids at ``theta`` (the table rests for many frames: cached)."""
        if theta not in cache:
            cache.clear()
            obs = Observations(fov, np.tile(np.array(theta), (len(fov), 1)), np.zeros(len(fov)))
            cache[theta] = (obs, model.predict(p, obs)[0])
        return cache[theta]

    def scene(t_s: float, counter: int) -> list[Spot]:
        if not lit():
            return []
        a = angles()
        obs, uv0 = clean((a.get("outer", 0.0), a.get("middle", 0.0), a.get("inner", 0.0)))
        uv = uv0 + sigma * frame_noise(seed, np.full(len(fov), counter & INDEX_MASK), slots)
        seen = visible(model, p, obs, uv)
        return [Spot(int(fov[j]), float(uv[j, 0]), float(uv[j, 1]), sigma_px=sigma, flux=1.0) for j in np.flatnonzero(seen)]

    return scene
