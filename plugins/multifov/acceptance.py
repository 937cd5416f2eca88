"""The ``star_sensor_acceptance`` analysis: a calibrated sensor's verification track against its calibration.

The calibration (a ``multifov-calibration/1`` file, ``ctx.args["calibration"]``, relative to the procedure's
folder) gives the model and its fitted parameters (effects included, star direction as fitted); the stand's
``nominal.multifov`` section the geometry. On the track's points (frames averaged per point) it measures:

- ``spot_error_px`` {FOV: max over points of |measured − predicted| centroid} (px);
- ``intra_fov_error_arcsec`` {FOV: RMS angular-distance error between its points} and
  ``inter_fov_error_arcsec`` {"j-k": RMS between the points of two FOVs}: docs/conventions.md §6 with the
  calibrated model applied to the new data (measured directions back-projected, reference directions
  through the calibrated table chain).

A sensor that changed since its calibration (a detector tilted by a shock, a focal length drifted) shows
here as errors beyond its data sheet. The model modules load on use (the plugin registers :data:`MEASUREMENTS`).
"""
from __future__ import annotations

import math
from typing import Any

from metrostand.errors import UserError
from metrostand.hooks import Measurement

ARCSEC_PER_RAD = 180.0 / math.pi * 3600.0

MEASUREMENTS = (
    Measurement("spot_error_px", "px", ("fov",), "largest |measured - predicted| centroid of a track point, per FOV"),
    Measurement("intra_fov_error_arcsec", "arcsec", ("fov",), "RMS angular-distance error between the points of a FOV "
                                                              "(docs/conventions.md §6)"),
    Measurement("inter_fov_error_arcsec", "arcsec", ("fov_pair",), "RMS angular-distance error between the points of two "
                                                                   "FOVs (docs/conventions.md §6)"),
)


def _value(pars: dict[str, Any], where: tuple[str, ...], key: str, path: str) -> float:
    """The finite ``value`` at ``parameters.<where>`` of a calibration (``key``: the model's name of it); a UserError
    naming the file and the key when it is missing."""
    entry: Any = pars
    for part in where:
        entry = entry.get(part) if isinstance(entry, dict) else None
    value = entry.get("value") if isinstance(entry, dict) else None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise UserError(f"calibration has no value for {key} (parameters.{'.'.join(where)}.value)", file=path,
                        hint="nothing moved: give args.calibration the complete calibration of this sensor, or calibrate it again")
    return float(value)


def calibrated_model(doc: dict[str, Any], nominal: dict[str, Any], path: str) -> tuple[Any, Any]:
    """The model (geometry of ``nominal``, the calibration's effects) and the calibration's parameter vector; a
    UserError naming the calibration file ``path`` and the first parameter the model needs that it lacks."""
    from .model import MultiFovModel
    from .simulate import build_effects
    from .simulate import geometry_of

    effects = build_effects([{"id": e["id"], **e.get("settings", {})} for e in doc.get("effects", [])])
    model = MultiFovModel(geometry_of(nominal), effects)
    pars = doc.get("parameters") if isinstance(doc.get("parameters"), dict) else {}
    p = model.vector(*(_value(pars, (k,), k, path) for k in ("alpha", "beta")))
    fovs = pars.get("fovs") if isinstance(pars.get("fovs"), dict) else {}
    absent = [str(f) for f in model.layout.fov_ids if str(f) not in fovs]
    if absent:
        raise UserError(f"calibration has no FOV {', '.join(absent)} of the stand's sensor (it has {', '.join(fovs) or 'none'}: "
                        "FOVs of another sensor?)", file=path,
                        hint="nothing moved: accept a sensor against its own calibration, with the stand's nominal FOVs")
    for key, i in model.layout.index.items():
        if key in ("star_xi", "star_eta"):
            continue
        name, _, fid = key[:-1].partition("[")
        base = "." not in name
        p[i] = _value(pars, ("fovs", fid, name) if base else ("extensions", key), key, path)
    return model, p


def check_calibration(ctx: Any) -> None:
    """Before anything moves: the calibration is of the unit under test (its ``sensor.serial``, when both are known)
    and holds every parameter the model needs (a UserError naming the file and the key)."""
    from .calibration import FORMAT
    from .nominal import of_stand

    doc, source = ctx.reference("calibration", FORMAT, "star_sensor_acceptance")
    ctx.refuse_other_unit((doc.get("sensor") or {}).get("serial") or "", source)
    nominal = ctx.nominal or of_stand(ctx.stand)
    if nominal:  # without it the analysis says so when it runs
        calibrated_model(doc, nominal, source["path"])


def run(points: list[Any], ctx: Any) -> dict[str, Any]:
    import numpy as np

    from .calibration import FORMAT
    from .dataset import dataset_from_run
    from .metrics import angular_distance_errors
    from .spots import fov_of

    doc, source = ctx.reference("calibration", FORMAT, "star_sensor_acceptance")
    ds = dataset_from_run(points, ctx, "star_sensor_acceptance")
    model, p = calibrated_model(doc, ds.nominal_block(), source["path"])
    obs = ds.points()
    uv, _ = model.predict(p, obs)
    d = obs.uv_px - uv
    err = np.hypot(d[:, 0], d[:, 1])
    ids = [int(f) for f in np.unique(obs.fov)]
    ade = angular_distance_errors(model, p, obs)
    seq = {(fov_of(pt), pt.index): pt.seq for pt in points}
    return {
        "calibration": source,
        "points": int(len(obs)),
        "measurements": {
            "spot_error_px": {str(f): float(err[obs.fov == f].max()) for f in ids},
            "intra_fov_error_arcsec": {k: v * ARCSEC_PER_RAD for k, v in ade["intra_fov_rad"].items()},
            "inter_fov_error_arcsec": {k: v * ARCSEC_PER_RAD for k, v in ade["inter_fov_rad"].items()},
        },
        "point_residuals": [{"seq": seq.get((int(f), int(i))), "fov": int(f), "du_px": float(a), "dv_px": float(b)}
                            for f, i, (a, b) in zip(obs.fov, obs.point, d)],
    }


def summarize(doc: dict[str, Any]) -> list[str]:
    m = doc["measurements"]
    lines = [f"{doc['points']} points against {doc['calibration']['path']}"]
    lines += [f"{name}: " + ", ".join(f"{k} {v:.3g}" for k, v in m[name].items()) for name in m]
    return lines
