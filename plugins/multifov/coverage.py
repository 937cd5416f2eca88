"""The budget's coverage check in simulation (docs/uncertainty.md): do the 95 % intervals cover the truth?

Each trial simulates a protocol whose sensor saw the turntable at its *true* angles, the reported ones plus
the Type B errors drawn from the stand's declared distributions (one draw per point for a per-point
input: the frames of a point share its settled position), calibrates from the reported angles, computes the
linear budget and records for every measurand whether |ŷ − y| ≤ U (the full budget) and whether
|ŷ − y| ≤ t·u_A (the fit's Type A σ alone, with its own coverage factor).
"""
from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from metrostand.plugins.uncertainty.budget import coverage_factor, linear_budget
from metrostand.plugins.uncertainty.inputs import TypeBInput

from .budget import AnglePerturbations, MultiFovBudget
from .dataset import Dataset, Frames
from .estimator import calibrate
from .model import Observations
from .simulate import geometry_of, simulate_dataset, truth_model


def simulate_with_errors(nominal: dict[str, Any], truth: dict[str, Any], inputs: Sequence[TypeBInput], seed: int,
                         sigma_px: float | None = None, **track: Any) -> Dataset:
    """A data set of the protocol ``track`` whose centroids were made at the true angles (reported + the drawn
    Type B errors) with centroid noise ``sigma_px`` (default the nominal block's), reporting the reported angles."""
    rng = np.random.default_rng(seed)
    clean = simulate_dataset(nominal, truth, seed=seed, sigma_px=0.0, **track)
    fr = clean.frames
    model, p = truth_model(geometry_of(nominal), truth)
    first, of_point = clean.point_index()
    pert = AnglePerturbations(model.geometry.axes, model.star_direction(p), fr.angles_deg[first])
    dtheta = pert.apply({x: x.sample(rng, pert.draw_size(x)) for x in inputs})[of_point]
    seen = Observations(fr.fov, fr.angles_deg + np.rad2deg(dtheta), fr.t_s)
    sigma = nominal.get("centroid_sigma_px", 0.0) if sigma_px is None else sigma_px
    uv = model.predict(p, seen)[0] + sigma * rng.standard_normal((len(fr), 2))
    nom = {**nominal, "centroid_sigma_px": sigma}
    return Dataset.from_nominal(nom, Frames(fr.fov, fr.point, fr.frame, fr.t_s, fr.angles_deg, uv, fr.test), "coverage",
                                simulation={"truth": truth, "seed": seed})


def trial(args: tuple[dict[str, Any], dict[str, Any], list[TypeBInput], int, float | None, dict[str, Any]]) -> dict[str, Any]:
    """One coverage trial: per measurand the error ŷ − y, U, u_A and the Type A coverage factor."""
    nominal, truth, inputs, seed, sigma_px, track = args
    ds = simulate_with_errors(nominal, truth, inputs, seed, sigma_px, **track)
    res = calibrate(ds)
    pb = MultiFovBudget(res)
    lin = linear_budget(pb, inputs)
    tmodel, tp = truth_model(res.model.geometry, truth)
    err = pb.values(res.p) - pb.values(tp)
    ua, dof = pb.type_a()
    return {"keys": [m["key"] for m in lin], "error": err.tolist(), "U": [m["expanded_uncertainty"] for m in lin],
            "u_a": ua.tolist(), "k_a": coverage_factor(dof)}


def run(nominal: dict[str, Any], truth: dict[str, Any], inputs: Sequence[TypeBInput], trials: int, seed: int = 1,
        sigma_px: float | None = None, workers: int | None = None, **track: Any) -> dict[str, Any]:
    """``trials`` coverage trials (in parallel) and the fractions covered: pooled over all measurands and per one."""
    from metrostand.parallel import map_trials

    jobs = [(nominal, truth, list(inputs), seed * 1_000_003 + t, sigma_px, dict(track)) for t in range(trials)]
    rs = map_trials(trial, jobs, workers)
    err = np.array([r["error"] for r in rs])
    U = np.array([r["U"] for r in rs])
    ua = np.array([r["u_a"] for r in rs]) * np.array([r["k_a"] for r in rs])[:, None]
    full, only_a = np.abs(err) <= U, np.abs(err) <= ua
    keys = rs[0]["keys"]
    return {"trials": trials, "measurands": len(keys), "covered_full": float(full.mean()), "covered_type_a": float(only_a.mean()),
            "per_measurand": {k: {"full": float(full[:, i].mean()), "type_a": float(only_a[:, i].mean())} for i, k in enumerate(keys)},
            "z_rms_full": float(np.sqrt(np.mean((err / (U / 1.96)) ** 2))), "track": dict(track), "sigma_px": sigma_px}
