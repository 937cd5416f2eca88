"""What ``sky calibrate`` and ``sky evaluate`` do with identified frames: the base fit, the sky candidates
(zenith from the nominal pointing, frame times), the diagnosis, and the models written to / read from OUT.json."""
from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from .calibrate import SkyCamera, SkyFit, fit_sky, initial_camera, pooled_pairs, weighted_rms
from .catalog import default_catalog
from .effects import SKY_EFFECT_IDS, SkyEffect, atmospheric_refraction, proper_motion, stellar_aberration
from .site import SiteFit, fit_site


def sky_effects(frames: Sequence[Any], ids: Sequence[str], site: SiteFit | None, catalogue_epoch: float
                ) -> tuple[list[SkyEffect], dict[str, str]]:
    """The sky effects ``ids`` built for ``frames``; those that cannot be built, with the reason."""
    out, missing = [], {}
    timed = all(f.frame is not None and f.frame.time is not None for f in frames)
    for eid in ids:
        if eid in ("stellar_aberration", "proper_motion") and not timed:
            missing[eid] = "a frame has no time in its name"
        elif eid == "atmospheric_refraction" and site is None:
            missing[eid] = "no zenith direction: fewer than 3 frames with a nominal Alt/Az in their names"
        elif eid == "stellar_aberration":
            out.append(stellar_aberration(frames))
        elif eid == "proper_motion":
            out.append(proper_motion(frames, catalogue_epoch))
        elif eid == "atmospheric_refraction":
            zenith = {f.name: site.zenith(f.frame.time if f.frame else None) for f in frames}
            out.append(atmospheric_refraction(frames, zenith, {"zenith": site.to_json()}))
    return out, missing


def estimate_site(frames: Sequence[Any], fit: SkyFit) -> SiteFit | None:
    """The zenith from the fitted boresights and the names' nominal Alt/Az (None with fewer than 3 such frames)."""
    pick = [k for k, f in enumerate(frames) if f.frame and f.frame.alt_deg is not None and f.frame.az_deg is not None]
    if len(pick) < 3:
        return None
    return fit_site(np.array([fit.attitudes[k][2] for k in pick]), [frames[k].frame.alt_deg for k in pick],
                    [frames[k].frame.az_deg for k in pick], [frames[k].frame.time for k in pick])


def calibrate_and_diagnose(frames: Sequence[Any], pixel_pitch_mm: float, image_size_px: tuple[int, int], focal_mm: float,
                           alpha: float = 0.01, pair_weights: bool = False):
    """Base fit, zenith, sky candidates and the diagnosis on the solved frames: (base fit, camera, site, diagnosis);
    ``pair_weights``: weighted pair statistics (docs/sky.md)."""
    from .diagnosis import diagnose_sky
    solved = [f for f in frames if f.ok]
    camera = SkyCamera(pixel_pitch_mm, image_size_px)
    base = fit_sky(solved, camera, initial_camera(camera, focal_mm))
    site = estimate_site(solved, base)
    sky, missing = sky_effects(solved, SKY_EFFECT_IDS, site, default_catalog().epoch_proper_motion)
    diag = diagnose_sky(solved, pixel_pitch_mm, image_size_px, base, sky, alpha=alpha, not_built=missing, pair_weights=pair_weights)
    return base, camera, site, diag


def model_document(stage) -> dict[str, Any]:
    """A fitted model as OUT.json keeps it for ``sky evaluate``."""
    return {"camera_effects": [e.id for e in stage.camera.effects], "sky_effects": [e.id for e in stage.sky],
            "values": dict(zip(stage.fit.names, map(float, stage.fit.values))), "sigma0_px": stage.fit.sigma0_px}


def output_document(frames: Sequence[Any], base: SkyFit, camera: SkyCamera, site: SiteFit | None, diag) -> dict[str, Any]:
    """OUT.json of ``sky calibrate``: ``sky-calibration/1`` with the ``multifov-diagnosis/1`` fields, the zenith
    estimate and both models."""
    from .commands import calibration_document

    doc = calibration_document(frames, base, camera)
    doc.update(diag.result)
    doc["diagnosis_format"] = "multifov-diagnosis/1"
    doc["site"] = site.to_json() if site else None
    doc["models"] = {"baseline": model_document(diag.baseline), "extended": model_document(diag.extended),
                     "pair_sigma0_px": diag.cv["baseline"]["pair_weight_sigma0_px"]}
    return doc


def evaluate(frames: Sequence[Any], doc: dict[str, Any]) -> dict[str, Any]:
    """``sky-evaluation/1``: each solved frame's attitude re-solved with each model of ``doc`` fixed; pair errors
    (weighted RMS, the weights of both models from the baseline's σ0) and their noise floor."""
    from metrostand.plugins.diagnosis.diagnose import registry_effects

    factories = registry_effects()
    solved = [f for f in frames if f.ok]
    cam_doc = doc["camera"]
    site = SiteFit.from_json(doc["site"]) if doc.get("site") else None
    out: dict[str, Any] = {"format": "sky-evaluation/1", "model": doc.get("source", ""), "frames": [],
                           "excluded": [{"name": f.name, "status": f.status, "message": f.message} for f in frames if not f.ok]}
    per_frame: dict[str, dict] = {f.name: {"name": f.name, "matched": int(f.source.size)} for f in solved}
    pair_sigma0 = doc["models"].get("pair_sigma0_px")  # one weighting for both models, the calibration's (docs/sky.md)
    for key in ("baseline", "extended"):
        m = doc["models"][key]
        camera = SkyCamera(cam_doc["pixel_pitch_mm"], tuple(cam_doc["image_size_px"]), [factories[e]() for e in m["camera_effects"]])
        sky, missing = sky_effects(solved, m["sky_effects"], site, default_catalog().epoch_proper_motion)
        if missing:
            raise ValueError(f"model {key} needs {', '.join(missing)}: {'; '.join(missing.values())}")
        names = list(camera.names) + [e.key for e in sky]
        values = np.array([m["values"][n] for n in names])
        fits = []
        for f in solved:
            ev = fit_sky([f], camera, values, sky=sky, free=[], sigma0=m["sigma0_px"], pair_sigma0=pair_sigma0)
            fits.append(ev)
            per_frame[f.name][key] = {"pair_rms_arcsec": ev.pair_rms_arcsec(), "pairs": int(ev.pair_errors_arcsec[0].size),
                                      "stars": int(ev.kept[0].sum()), "residual_rms_px": ev.residual_rms_px(),
                                      "noise_floor_pair_rms_arcsec": ev.noise_floor_pair_rms_arcsec()}
        errors, noise, weights = pooled_pairs(fits)
        pairs = int(sum(e.size for e in errors))
        out[key] = {"effects": m["camera_effects"] + m["sky_effects"],
                    "pair_rms_arcsec": weighted_rms(errors, weights) if pairs else None, "pairs": pairs,
                    "stars": int(sum(r[key]["stars"] for r in per_frame.values())),
                    "noise_floor_pair_rms_arcsec": weighted_rms(noise, weights, squared=True) if pairs else None,
                    "per_frame": {n: r[key]["pair_rms_arcsec"] for n, r in per_frame.items()}}
        if pairs:
            out[key]["to_noise_floor"] = out[key]["pair_rms_arcsec"] / out[key]["noise_floor_pair_rms_arcsec"]
    # the noise floor of the evaluated star set: the extended model's kept stars, from their centroid σ alone
    out["noise_floor_pair_rms_arcsec"] = out["extended"]["noise_floor_pair_rms_arcsec"]
    out["extended_to_noise_floor"] = out["extended"].get("to_noise_floor")
    out["frames"] = list(per_frame.values())
    return out
