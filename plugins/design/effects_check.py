"""The effects check of a designed track: data with a hidden catalogue effect, simulated on the track, diagnosed;
is the effect named, and is the structure with it fitted within 2σ of the truth?"""
from __future__ import annotations

from typing import Any

import numpy as np

from metrostand.plugins.multifov.calibration import propagate, structure_angles
from metrostand.plugins.multifov.track import Track

# sizes of the four effects the paper's track hides (issue 14): 15″ axis non-orthogonality, and r⁶ distortion, focal
# drift, star-simulator drift small enough that the paper's fit absorbs them (measured in benchmarks/bench_design.py)
HIDDEN = {
    "axis_nonorthogonality": {"eps_om": 7.27e-5, "eps_mi": 7.27e-5},
    "radial_distortion_high_order": {"q3": 4.0e-9},
    "focal_drift": {"kappa": 9.5e-7},
    "star_simulator_drift": {"alpha_rate": 5.0e-10, "beta_rate": 5.0e-10},
}


def hidden_scales() -> dict[str, float]:
    """The :data:`HIDDEN` sizes as multiples of each effect's stated size (``metrostand design --effect-scale``)."""
    from metrostand.plugins.diagnosis.diagnose import registry_effects

    factories = registry_effects()
    return {eid: min(abs(v) / factories[eid].stated()[k] for k, v in values.items()) for eid, values in HIDDEN.items()}


def check(nominal: dict[str, Any], truth: dict[str, Any], track: Track, sigma_px: float, effect: dict[str, Any],
          seed: int) -> dict[str, Any]:
    """Simulate ``track`` with ``effect`` (``{id, values...}``), diagnose it: causes named, and per structure angle the
    error of the extended fit against the truth over its σ."""
    from metrostand.plugins.diagnosis.commands import problem_from_dataset
    from metrostand.plugins.diagnosis.diagnose import diagnose
    from metrostand.plugins.multifov.simulate import simulate_dataset, truth_model
    from metrostand.plugins.multifov.simulate import build_effects

    effs = build_effects([effect])
    ds = simulate_dataset(nominal, truth, seed=seed, sigma_px=sigma_px, effects=effs, points=track)
    problem = problem_from_dataset(ds)
    d = diagnose(problem, alternatives=False)
    stage = d.extended
    tmodel, tp = truth_model(ds.geometry(), truth, effs)
    model, p = stage.model, stage.fit.p
    cov = np.zeros((model.layout.size, model.layout.size))
    idx = np.flatnonzero(stage.fit.free)
    cov[np.ix_(idx, idx)] = stage.fit.cov
    ids = model.geometry.fov_ids
    z = {}
    for k in ids[1:]:
        nom = tuple(structure_angles(tmodel, tp, k, (0.0, 0.0, 0.0)))
        fn = lambda q, k=k, nom=nom: structure_angles(model, q, k, nom)  # noqa: E731
        cols = [model.layout.index[f"{nm}[{f}]"] for f in (ids[0], k) for nm in ("yaw", "pitch", "roll")]
        err = fn(p) - structure_angles(tmodel, tp, k, nom)
        s = propagate(fn, p, cols, cov)
        z.update({f"{k}->{ids[0]}.{a}": float(e / si) for a, e, si in zip(("yaw", "pitch", "roll"), err, s)})
    return {"effect": effect["id"], "causes": [c["effect"] for c in d.result["causes"]], "structure_z": z,
            "named": effect["id"] in [c["effect"] for c in d.result["causes"]], "within_2sigma": max(abs(v) for v in z.values()) <= 2.0,
            "seconds": d.result["solver"]["seconds"]}


def residual_rms(nominal: dict[str, Any], truth: dict[str, Any], track: Track, sigma_px: float,
                 effect: dict[str, Any] | None, seed: int) -> float:
    """RMS (px) of the paper's two-stage fit's residuals on ``track`` simulated with ``effect`` (None: without)."""
    from metrostand.plugins.multifov.estimator import calibrate
    from metrostand.plugins.multifov.simulate import simulate_dataset
    from metrostand.plugins.multifov.simulate import build_effects

    effs = build_effects([effect]) if effect else []
    return float(calibrate(simulate_dataset(nominal, truth, seed=seed, sigma_px=sigma_px, effects=effs, points=track)).stage2.rms_px)
