"""The diagnosis of issue 5 on sky frames: what the base camera model misses, which catalogue and sky
effects explain it, what they gain on frames left out of the fit, and which effects these frames cannot see.

Statistics, as the turntable diagnosis (:mod:`metrostand.plugins.diagnosis.diagnose`) and with its
functions (χ² tail ``log_sf``, structure projections ``structure.projector`` / ``structure.explained``, the
forward selection ``selection.forward_select``):

- the base fit (:func:`.calibrate.fit_sky`) sets σ0, the scatter the centroid σ do not explain; the χ²
  test is against the centroid σ alone; the candidates are fitted on top at that fixed weighting and on
  the base fit's stars (kept set fixed), so their χ² are comparable;
- evidence of a candidate: likelihood ratio Δχ² on its number of parameters, divided by its χ²/dof when
  that exceeds 1; Bonferroni over the candidates of the step; forward selection while adjusted p < α;
- a significant candidate is named only if its held-out gain is real: leave-one-frame-out cross-validation
  (fit on the other frames; the held-out frame's attitude re-solved with the model fixed; RMS of its
  star-pair angular-distance errors, pooled over the splits) must drop by more than the jackknife error of
  that drop over the held-out frames (a χ² drop alone does not name an effect);
- observability of each effect not named: its signature at the stated magnitude, with the final model's
  parameters (camera, sky, attitudes) projected out, gives the noncentrality and the power of the step's
  test; below 50 % it is listed as unobservable, with the pair-angle bias that absorbing it hides.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any, Callable, Sequence

import numpy as np

from metrostand.plugins.diagnosis import structure
from metrostand.plugins.diagnosis.diagnose import chi2_dof_band, failing_tests, log_sf, refit_row, registry_effects
from metrostand.plugins.diagnosis.selection import Scored, forward_select

from .calibrate import ARCSEC, SkyCamera, SkyFit, apparent_directions, fit_sky, pooled_pairs, weighted_rms
from .effects import SkyEffect, apparent

CAMERA_EFFECT_IDS = ("centroid_pixel_phase", "detector_tilt", "radial_distortion_high_order")
EVIDENCE_VARIABLE = {"centroid_pixel_phase": "subpixel_phase", "detector_tilt": "image_position",
                     "radial_distortion_high_order": "radius", "atmospheric_refraction": "atmospheric_refraction",
                     "stellar_aberration": "stellar_aberration", "proper_motion": "proper_motion"}


@dataclass
class SkyStage:
    """A model (camera-stage effects, sky effects) fitted to frames."""

    camera: SkyCamera
    sky: list[SkyEffect]
    fit: SkyFit

    @property
    def effects(self) -> list[str]:
        return [e.id for e in self.camera.effects] + [e.id for e in self.sky]


@dataclass
class SkyModel:
    """A model of the forward selection: its fitted stage and effects, the effect it adds to the model it
    extends ('' for the base), its test against that model (ln p on ``dof`` parameters), and its
    leave-one-frame-out result once asked."""

    stage: SkyStage
    camera_ids: list[str]
    sky: list[SkyEffect]
    effect: str = ""
    dof: int = 0
    log_p: float = 0.0
    cv: dict[str, Any] | None = None


def fit_stage(frames: Sequence[Any], pixel_pitch_mm: float, image_size_px: tuple[int, int], camera_effects: Sequence[Any],
              sky: Sequence[SkyEffect], start: SkyFit, **options: Any) -> SkyStage:
    """Fit a model from the values of ``start`` (by name; new parameters start at 0)."""
    camera = SkyCamera(pixel_pitch_mm, image_size_px, list(camera_effects))
    names = list(camera.names) + [e.key for e in sky]
    known = dict(zip(start.names, start.values))
    values = np.array([known.get(n, 0.0) for n in names])
    return SkyStage(camera, list(sky), fit_sky(frames, camera, values, sky=sky, **options))


def evaluate_frame(stage: SkyStage, frame: Any, sigma0: float, pair_sigma0: float | None = None) -> SkyFit:
    """A frame's attitude solved with the model held fixed (5σ clipping at ``sigma0``); its pair errors, weighted
    with ``pair_sigma0`` (default ``sigma0``)."""
    return fit_sky([frame], stage.camera, stage.fit.values, sky=stage.sky, free=[], sigma0=sigma0, pair_sigma0=pair_sigma0)


def cross_validate(frames: Sequence[Any], make: Callable[[Sequence[Any]], SkyStage], pair_sigma0: float | None = None
                   ) -> dict[str, Any]:
    """Leave-one-frame-out: ``make(train)`` fits a model; each held-out frame is evaluated with it fixed. With
    the pair RMS of the held-out stars and their noise floor (the pair RMS their centroid σ alone would give),
    both weighted alike (:func:`.calibrate.pair_noise` with ``pair_sigma0``, the same for every model compared;
    None: the plain RMS)."""
    rows, fits = [], []
    for k, held in enumerate(frames):
        stage = make([f for j, f in enumerate(frames) if j != k])
        ev = evaluate_frame(stage, held, stage.fit.sigma0_px, pair_sigma0)
        fits.append(ev)
        rows.append({"held_out": held.name, "pair_rms_arcsec": ev.pair_rms_arcsec(), "pairs": int(ev.pair_errors_arcsec[0].size),
                     "weight": ev.pair_weight(), "noise_floor_pair_rms_arcsec": ev.noise_floor_pair_rms_arcsec(),
                     "residual_rms_px": ev.residual_rms_px(), "stars": int(ev.kept[0].sum())})
    errors, noise, weights = pooled_pairs(fits)
    rms, nf = weighted_rms(errors, weights), weighted_rms(noise, weights, squared=True)
    return {"splits": rows, "pair_rms_arcsec": rms, "pairs": int(sum(r["pairs"] for r in rows)),
            "stars": int(sum(r["stars"] for r in rows)), "noise_floor_pair_rms_arcsec": nf, "to_noise_floor": rms / nf,
            "unweighted_pair_rms_arcsec": float(np.sqrt(np.mean(np.concatenate(errors) ** 2))),
            "unweighted_noise_floor_pair_rms_arcsec": float(np.sqrt(np.mean(np.concatenate(noise)))),
            "pair_weight_sigma0_px": pair_sigma0}


def heldout_gain(before: dict[str, Any], after: dict[str, Any]) -> tuple[float, float]:
    """Pooled held-out pair RMS gain (arcsec) of ``after`` over ``before`` (two :func:`cross_validate` results on
    the same frames) and its jackknife error over the held-out frames (each left out of the pooling in turn)."""
    def pooled(cv: dict[str, Any], skip: int | None) -> float:
        rows = [r for k, r in enumerate(cv["splits"]) if k != skip]
        return float(np.sqrt(sum(r["pair_rms_arcsec"] ** 2 * r["weight"] for r in rows) / sum(r["weight"] for r in rows)))

    gain = pooled(before, None) - pooled(after, None)
    n = len(before["splits"])
    if n < 2:
        return gain, float("inf")
    g = np.array([pooled(before, k) - pooled(after, k) for k in range(n)])
    return gain, float(np.sqrt((n - 1) / n * np.sum((g - g.mean()) ** 2)))


# -- signatures, structure, observability ------------------------------------------------------------------
def _row_weights(fit: SkyFit, frames: Sequence[Any]) -> np.ndarray:
    return np.concatenate([np.repeat(1 / np.sqrt(f.sigma[m] ** 2 + fit.sigma0_px**2), 2) for f, m in zip(frames, fit.kept)])


def predict(stage: SkyStage, frames: Sequence[Any], values: np.ndarray) -> np.ndarray:
    """Centroids (2n,) of the stage's kept stars at model ``values`` (attitudes as fitted), rows as the fit's."""
    n_cam = len(stage.camera.names)
    out = []
    for f, a, m in zip(frames, stage.fit.attitudes, stage.fit.kept):
        w = apparent_directions(f, stage.sky, values[n_cam:])[0][m] @ a.T
        out.append(stage.camera.project(values[:n_cam], w)[0].ravel())
    return np.concatenate(out)


def signature(stage: SkyStage, frames: Sequence[Any], camera_effect: Any | None, sky: SkyEffect | None) -> tuple[np.ndarray, dict]:
    """Centroid shifts (2n, k) px of one more effect at its stated magnitude (per parameter), and those magnitudes."""
    cam_eff = list(stage.camera.effects) + ([camera_effect] if camera_effect is not None else [])
    sky_eff = stage.sky + ([sky] if sky is not None else [])
    ext = SkyStage(SkyCamera(stage.camera.pixel_pitch_mm, stage.camera.image_size_px, cam_eff), sky_eff, stage.fit)
    names = list(ext.camera.names) + [e.key for e in sky_eff]
    known = dict(zip(stage.fit.names, stage.fit.values))
    base = np.array([known.get(n, 0.0) for n in names])
    if sky is not None:
        stated = {sky.key: sky.stated}
    else:
        mags = camera_effect.stated()
        stated = {k: mags[k.split(".", 1)[1]] for k in names if k.startswith(camera_effect.id + ".")}
    cols = []
    for key, mag in stated.items():
        i = names.index(key)
        hi, lo = base.copy(), base.copy()
        hi[i], lo[i] = base[i] + 1e-3 * mag, base[i] - 1e-3 * mag
        cols.append((predict(ext, frames, hi) - predict(ext, frames, lo)) / 2e-3)
    return np.column_stack(cols), stated


def _interleave(cu: np.ndarray, cv: np.ndarray) -> np.ndarray:
    X = np.zeros((2 * len(cu), cu.shape[1] + cv.shape[1]))
    X[0::2, :cu.shape[1]], X[1::2, cu.shape[1]:] = cu, cv
    return X


def _frame_plate_scale(uv_centred: np.ndarray, frame_of: np.ndarray, n_frames: int) -> np.ndarray:
    """Per frame, a linear plate change over its stars (2n, 3 per frame): isotropic scale (du, dv) = (x, y),
    anisotropic (x, −y) and shear (y, x), x and y from the principal point in units of 500 px. The common
    part the camera model holds (f, distortion) is projected out with the fit's Jacobian; a rotation is
    the attitude's."""
    d = uv_centred / 500.0
    cols = []
    for k in range(n_frames):
        on = (frame_of == k).astype(float)
        for du, dv in ((d[:, 0], d[:, 1]), (d[:, 0], -d[:, 1]), (d[:, 1], d[:, 0])):
            c = np.zeros(2 * len(on))
            c[0::2], c[1::2] = du * on, dv * on
            cols.append(c)
    return np.column_stack(cols)


def residual_tests(stage: SkyStage, frames: Sequence[Any], sky_candidates: Sequence[SkyEffect], signals: bool = False
                   ) -> list[dict]:
    """Residual structure of a fit against image position, radius, sub-pixel phase, magnitude, each frame's
    plate scale (with two frames or more) and the sky effects' own fields, its Jacobian projected out
    (``structure.explained``); ``size_px`` the RMS per coordinate of the structure the basis fits (``signals``:
    also that structure, (2n,) px, under ``signal``)."""
    fit = stage.fit
    r, Q, w = fit.weighted_residuals, structure.projector(fit.jac), _row_weights(fit, frames)
    # the basis on the predicted positions: on the measured ones its linear part would hold the residuals
    uv = np.concatenate([np.column_stack([f.u[m], f.v[m]]) - r_ for f, m, r_ in zip(frames, fit.kept, fit.residuals)])
    mag = np.concatenate([f.mag[m] for f, m in zip(frames, fit.kept)])
    size = np.asarray(stage.camera.image_size_px, float)
    z = 2 * uv / size - 1
    poly = np.column_stack([z[:, 0] ** i * z[:, 1] ** j for i in range(5) for j in range(5 - i) if i + j >= 1])
    cam = fit.camera()
    d = uv - np.array([cam["x0"], cam["y0"]])
    rad = np.linalg.norm(d, axis=1)
    powers = np.column_stack([(rad / rad.max()) ** k for k in range(1, 8)])
    ph = 2 * np.pi * (uv % 1.0)
    tests = {"image_position": _interleave(poly, poly), "radius": structure.radial(d / rad[:, None], powers),
             "subpixel_phase": _interleave(np.column_stack([np.sin(ph[:, 0]), np.cos(ph[:, 0])]),
                                           np.column_stack([np.sin(ph[:, 1]), np.cos(ph[:, 1])])),
             "magnitude": _interleave(structure.legendre(mag, 3), structure.legendre(mag, 3))}
    if len(frames) > 1:
        frame_of = np.concatenate([np.full(int(m.sum()), k) for k, m in enumerate(fit.kept)])
        tests["frame_plate_scale"] = _frame_plate_scale(d, frame_of, len(frames))
    for e in sky_candidates:
        tests[e.id] = signature(stage, frames, None, e)[0]
    scale = max(1.0, fit.chi2_dof)
    out = []
    for name, X in tests.items():
        stat, dof, fitted = structure.explained(r, X * w[:, None], Q)
        shift = fitted / w
        row = {"variable": name, "statistic": stat / scale, "dof": dof, "p_value": float(np.exp(log_sf(stat / scale, dof))),
               "size_px": float(np.sqrt(np.mean(shift**2)))}
        if signals:
            row["signal"] = shift
        out.append(row)
    return out


def detectability(stage: SkyStage, frames: Sequence[Any], cols_px: np.ndarray, alpha: float, family: int) -> dict[str, Any]:
    """Power of the selection test for a signature (2n, k) px against the stage's free parameters."""
    from scipy.stats import chi2, ncx2

    w = _row_weights(stage.fit, frames)
    Q = structure.projector(stage.fit.jac)
    cols = cols_px * w[:, None]
    W = cols - Q @ (Q.T @ cols)
    s = np.linalg.svd(W, compute_uv=False)
    k = W.shape[1]
    crit = chi2.isf(alpha / max(family, 1), k)
    lam_max, lam_min = float(s.max() ** 2), float(s.min() ** 2)
    pmax, pmin = (float(ncx2.sf(crit, k, max(lam, 1e-12))) for lam in (lam_max, lam_min))
    unabsorbed = W / w[:, None]
    return {"dof": k, "noncentrality_max": lam_max, "noncentrality_min": lam_min, "power_max": pmax, "power_min": pmin,
            "visible_fraction": float(np.linalg.norm(W) / max(np.linalg.norm(cols), 1e-300)),
            "signature_rms_px": float(np.sqrt(np.mean(cols_px**2))), "unabsorbed_rms_px": float(np.sqrt(np.mean(unabsorbed**2))),
            "unobservable": pmax < 0.5, "partly_unobservable": pmin < 0.5 <= pmax}


def absorbed_bias(stage: SkyStage, frames: Sequence[Any], shift_px: np.ndarray, sky: SkyEffect | None = None) -> dict[str, float]:
    """Pair-angle error (arcsec) left when the stage's model absorbs a centroid shift (2n,) px, rows as the
    fit's (of the effect ``sky`` on the directions, if given): noise-free centroids with the shift, the model
    refitted, angles against the true apparent directions."""
    shifted = predict(stage, frames, stage.fit.values) + shift_px
    fake, i = [], 0
    for f, m in zip(frames, stage.fit.kept):
        n = int(m.sum())
        uv = shifted[i: i + 2 * n].reshape(-1, 2)
        i += 2 * n
        fake.append(replace(f, u=uv[:, 0], v=uv[:, 1], sigma=f.sigma[m], s=f.s[m], ids=f.ids[m], mag=f.mag[m]))
    sky_fields = [replace(e, fields={f.name: e.fields[f.name][m] for f, m in zip(frames, stage.fit.kept)}) for e in stage.sky]
    camera = stage.camera
    refit = fit_sky(fake, camera, stage.fit.values, sky=sky_fields, sigma0=stage.fit.sigma0_px)
    n_cam = len(camera.names)
    errs = []
    for k, f in enumerate(fake):
        truth = apparent_directions(f, sky_fields, refit.values[n_cam:])[0]
        if sky is not None:
            truth = apparent(truth, [sky.fields[f.name][stage.fit.kept[k]]], np.array([sky.stated]))[0]
        w = camera.backproject(refit.values[:n_cam], np.column_stack([f.u, f.v]))
        a, b = np.triu_indices(len(w), 1)
        errs.append((np.arccos(np.clip(np.sum(w[a] * w[b], 1), -1, 1)) - np.arccos(np.clip(np.sum(truth[a] * truth[b], 1), -1, 1))) / ARCSEC)
    e = np.concatenate(errs)
    return {"pair_rms_arcsec": float(np.sqrt(np.mean(e**2))), "residual_rms_px": refit.residual_rms_px()}


# -- the diagnosis -----------------------------------------------------------------------------------------
@dataclass
class SkyDiagnosis:
    result: dict[str, Any]
    baseline: SkyStage
    extended: SkyStage
    cv: dict[str, dict] = field(default_factory=dict)
    unexplained_px: np.ndarray | None = None  # (2n,) the worst failing test's structure on the extended model's stars


def _summary(stage: SkyStage, cv: dict | None) -> dict[str, Any]:
    fit = stage.fit
    out = {"effects": stage.effects, "residual_rms_px": fit.residual_rms_px(), "chi2": fit.chi2, "dof": fit.dof,
           "chi2_dof": fit.chi2_dof, "sigma0_px": fit.sigma0_px, "pair_rms_arcsec": fit.pair_rms_arcsec(),
           "intra_fov_rad": {}, "inter_fov_rad": {},
           "parameters": {n: {"value": float(v), "sigma": float(s)} for n, v, s in zip(fit.names, fit.values, fit.sigma)}}
    if cv is not None:
        out["heldout_pair_rms_arcsec"] = cv["pair_rms_arcsec"]
        out["heldout_noise_floor_pair_rms_arcsec"] = cv["noise_floor_pair_rms_arcsec"]
        out["heldout_to_noise_floor"] = cv["to_noise_floor"]
        out["intra_fov_rad"] = {"1": cv["pair_rms_arcsec"] * ARCSEC}  # one FOV: its held-out pair error
    return out


STATUS = {"selected": "selected", "not confirmed": "significant, held-out gain not above its jackknife error"}


def _candidate_row(s: Scored[SkyModel, SkyModel]) -> dict[str, Any]:
    c, current = s.candidate, s.current
    fit, log_p, dof = c.stage.fit, c.log_p, c.dof
    row = {"step": s.step, "effect": c.effect, "settings": {}, "status": STATUS.get(s.verdict, "fitted"), "dof": dof,
           "trials": 1.0, "delta_chi2": current.stage.fit.chi2 - fit.chi2, "p_value": float(np.exp(log_p)),
           "log10_p": log_p / np.log(10), "p_adjusted": float(np.exp(s.log_p_adjusted))}
    n = 2 * sum(int(m.sum()) for m in fit.kept)
    row.update(delta_aic=row["delta_chi2"] - 2 * dof, delta_bic=row["delta_chi2"] - dof * np.log(n), chi2_dof=fit.chi2_dof,
               pair_rms_arcsec=fit.pair_rms_arcsec(),
               parameters={k: {"value": float(v), "sigma": float(sg)} for k, v, sg in zip(fit.names, fit.values, fit.sigma)
                           if k.startswith(c.effect + ".")})
    if c.cv is not None:
        row["heldout_pair_rms_arcsec"] = [current.cv["pair_rms_arcsec"], c.cv["pair_rms_arcsec"]]
        row["heldout_gain_arcsec"] = [c.cv["gain_arcsec"], c.cv["gain_jackknife_arcsec"]]
    return row


def diagnose_sky(frames: Sequence[Any], pixel_pitch_mm: float, image_size_px: tuple[int, int], base: SkyFit,
                 sky_candidates: Sequence[SkyEffect], *, alpha: float = 0.01, max_effects: int = 6,
                 not_built: dict[str, str] | None = None, pair_weights: bool = False) -> SkyDiagnosis:
    """Forward selection over the camera-stage catalogue effects and the sky effects on solved ``frames``;
    ``pair_weights``: the held-out pair statistics weighted with the base fit's σ0 (:func:`.calibrate.pair_noise`)."""
    frames = [f for f in frames if f.ok]
    factories = registry_effects()
    camera_ids = [e for e in CAMERA_EFFECT_IDS if e in factories]
    base_stage = SkyStage(SkyCamera(pixel_pitch_mm, image_size_px), [], base)
    sigma0, keep = base.sigma0_px, base.kept
    pair_sigma0 = sigma0 if pair_weights else None
    geometry = (pixel_pitch_mm, image_size_px)

    def make(cam_ids: Sequence[str], sky: Sequence[SkyEffect], start: SkyFit, **opt: Any) -> Callable:
        return lambda fr: fit_stage(fr, *geometry, [factories[e]() for e in cam_ids], sky, start, **opt)

    chi2_test = centroid_chi2(base, frames, alpha)
    tests = residual_tests(base_stage, frames, sky_candidates)

    by_sky = {e.id: e for e in sky_candidates}

    def remaining(m: SkyModel) -> list[str]:
        return [e for e in camera_ids if e not in m.camera_ids] + [e for e in by_sky if e not in {s.id for s in m.sky}]

    def fitted(current: SkyModel) -> list[SkyModel]:
        out = []
        for eid in remaining(current):
            c_ids = current.camera_ids + [eid] if eid in camera_ids else current.camera_ids
            s_in = current.sky + [by_sky[eid]] if eid in by_sky else current.sky
            cs = fit_stage(frames, *geometry, [factories[e]() for e in c_ids], s_in, current.stage.fit, sigma0=sigma0, keep=keep)
            dof = len(cs.fit.free) - len(current.stage.fit.free)
            stat = max(current.stage.fit.chi2 - cs.fit.chi2, 0.0) / max(1.0, cs.fit.chi2_dof)
            out.append(SkyModel(cs, c_ids, s_in, eid, dof, log_sf(stat, dof)))
        return out

    def confirmed(current: SkyModel, c: SkyModel) -> SkyModel | None:
        """Named only if its held-out gain is real: larger than the gain's jackknife error over the frames."""
        c.cv = cross_validate(frames, make(c.camera_ids, c.sky, c.stage.fit), pair_sigma0)
        gain, err = heldout_gain(current.cv, c.cv)
        c.cv["gain_arcsec"], c.cv["gain_jackknife_arcsec"] = gain, err
        return c if gain > err else None

    cv_base = cross_validate(frames, make([], [], base), pair_sigma0)
    sel = forward_select(SkyModel(base_stage, [], [], cv=cv_base), fitted, confirmed, alpha=alpha, max_steps=max_effects)
    stage, cv_cur, family = sel.model.stage, sel.model.cv, sel.family
    table = [_candidate_row(s) for s in sel.table]
    causes = [_cause(s, tests) for s in sel.chosen]
    chain = [{"effects": [], **cv_base}] + [{"effects": s.candidate.stage.effects, **s.candidate.cv} for s in sel.chosen]
    for eid, why in (not_built or {}).items():
        table.append({"step": 1, "effect": eid, "settings": {}, "status": f"not fitted: {why}", "dof": 0, "delta_chi2": 0.0,
                      "p_value": 1.0, "p_adjusted": 1.0})
    # the extended model as a normal calibration (σ0 and clipping of its own)
    extended = stage if stage is base_stage else fit_stage(frames, *geometry, stage.camera.effects, stage.sky, stage.fit)
    observ = []
    for eid in remaining(sel.model):
        cam_eff = factories[eid]() if eid in camera_ids else None
        sky_eff = by_sky.get(eid)
        cols, stated = signature(extended, frames, cam_eff, sky_eff)
        row = {"effect": eid, "settings": {}, "stated": {k.split(".", 1)[1]: v for k, v in stated.items()},
               **detectability(extended, frames, cols, alpha, family),
               "hidden_bias": absorbed_bias(extended, frames, cols.sum(axis=1), sky_eff),  # the effect at its stated magnitude
               "reveal_hint": sky_eff.reveal if sky_eff else cam_eff.reveal}
        observ.append(row)
    check = consistency(extended, frames, alpha)
    backward = [] if check["consistent"] else backward_elimination(extended, frames, [s.candidate.effect for s in sel.chosen], alpha)
    for c in causes:  # a cause is provisional when it does not survive the joint refit of an inconsistent model
        c["provisional"] = any(b["effect"] == c["effect"] and not b["survives"] for b in backward)
    result = {
        "chi2_test": chi2_test, "residual_tests": tests,
        "baseline": _summary(base_stage, cv_base),
        "extended": {**_summary(extended, cv_cur), **{k: v for k, v in check.items() if k != "signal"}},
        "unexplained": None if check["consistent"] else unexplained(extended, frames, check, [r for r in table if r["status"] == STATUS["not confirmed"]]),
        "backward_elimination": backward,
        "causes": causes, "candidates": table, "observability": observ,
        "unobservable": sorted({o["effect"] for o in observ if o["unobservable"]}),
        "absorption": absorption(base_stage, frames, sky_candidates, alpha, family),
        "cross_validation": {"method": "leave one frame out: fit on the others, the held-out frame's attitude re-solved with the model fixed",
                             "baseline": cv_base, "extended": cv_cur, "chain": chain},
        "selection": {"alpha": alpha, "test": "likelihood ratio (Δχ² / max(1, χ²/dof)) at the base fit's weighting, Bonferroni over "
                      "the candidates of each step; named only if the held-out pair error drops", "family_size_last_step": family},
    }
    return SkyDiagnosis(result, base_stage, extended, {"baseline": cv_base, "extended": cv_cur}, check["signal"])


def centroid_chi2(fit: SkyFit, frames: Sequence[Any], alpha: float) -> dict[str, Any]:
    """χ² of a fit's kept residuals against the centroid σ alone (σ0 left out), its p value and whether it is
    inside the two-sided (1 − α) band of χ²/dof."""
    from scipy.stats import chi2

    r2 = np.concatenate([np.sum(r**2, 1) for r in fit.residuals])
    s2 = np.concatenate([f.sigma[m] ** 2 for f, m in zip(frames, fit.kept)])
    value = float(np.sum(r2 / s2))
    band = chi2_dof_band(fit.dof, alpha)
    return {"chi2": value, "dof": fit.dof, "chi2_dof": value / fit.dof, "chi2_dof_band": band,
            "p_value": float(chi2.sf(value, fit.dof)), "sigma_px": float(np.median(np.sqrt(s2))),
            "sigma_source": "image_pipeline", "sigma0_px": fit.sigma0_px,
            "consistent": bool(band[0] <= value / fit.dof <= band[1])}


def consistency(stage: SkyStage, frames: Sequence[Any], alpha: float) -> dict[str, Any]:
    """The base model's tests on the extended model (issue 15): χ² against the centroid σ alone inside its
    (1 − α) band (a σ0 > 0 is scatter the centroid σ do not explain) and no residual test failing at α / number
    of tests; the failing tests with the size of their structure (px), worst first, and its variable."""
    chi2 = centroid_chi2(stage.fit, frames, alpha)
    tests = residual_tests(stage, frames, [], signals=True)
    failing = failing_tests(tests, alpha, lambda t: t["p_value"])
    return {"consistent": bool(chi2["consistent"] and not failing), "chi2_dof_band": chi2["chi2_dof_band"],
            "centroid_chi2": chi2, "residual_tests": [{k: v for k, v in t.items() if k != "signal"} for t in tests],
            "failing_tests": [{k: v for k, v in t.items() if k != "signal"} for t in failing],
            "variable": failing[0]["variable"] if failing else None,
            "structure_px": failing[0]["size_px"] if failing else None,
            "signal": failing[0]["signal"] if failing else None}


def unexplained(stage: SkyStage, frames: Sequence[Any], check: dict[str, Any], unconfirmed: Sequence[dict] = ()) -> dict[str, Any]:
    """What no named effect explains in an inconsistent extended model: the worst failing residual test, the
    size of its structure, the pair-angle bias it leaves when the model absorbs it, the scatter σ0 (px per
    coordinate) that the centroid σ do not explain, and the catalogue effects that were significant but not
    confirmed on held-out frames (``unconfirmed`` candidate rows: they may explain a part of it)."""
    seen: dict[str, dict] = {}
    for r in unconfirmed:  # the last step's row of each
        seen[r["effect"]] = {"effect": r["effect"], "step": r["step"], "delta_chi2": r["delta_chi2"],
                             "heldout_gain_arcsec": r.get("heldout_gain_arcsec")}
    out: dict[str, Any] = {"variable": check["variable"], "test": check["failing_tests"][0] if check["failing_tests"] else None,
                           "structure_px": check["structure_px"], "sigma0_px": stage.fit.sigma0_px,
                           "centroid_chi2_dof": check["centroid_chi2"]["chi2_dof"], "chi2_dof_band": check["chi2_dof_band"],
                           "significant_not_confirmed": list(seen.values())}
    if check["signal"] is None:
        out["note"] = ("no residual test points at a variable: the scatter is per star (σ0), as if the centroid σ were "
                       "too small or the stars moved at random")
        return out
    out["hidden_bias"] = absorbed_bias(stage, frames, check["signal"])
    return out


def backward_elimination(stage: SkyStage, frames: Sequence[Any], causes: Sequence[str], alpha: float) -> list[dict[str, Any]]:
    """Each named cause refitted out of the extended model with the others kept (joint refit, the extended
    model's σ0 and stars): its Δχ² / max(1, χ²/dof) on its parameters, Bonferroni over the causes. A cause
    that no longer holds is provisional."""
    out = []
    geometry = (stage.camera.pixel_pitch_mm, stage.camera.image_size_px)
    for eid in causes:
        cam = [e for e in stage.camera.effects if e.id != eid]
        without = fit_stage(frames, *geometry, cam, [e for e in stage.sky if e.id != eid], stage.fit,
                            sigma0=stage.fit.sigma0_px, keep=stage.fit.kept)
        out.append(refit_row(eid, without.fit.chi2 - stage.fit.chi2, stage.fit.chi2_dof,
                             len(stage.fit.free) - len(without.fit.free), len(causes), alpha))
    return out


def absorption(base: SkyStage, frames: Sequence[Any], sky: Sequence[SkyEffect], alpha: float, family: int) -> list[dict]:
    """How much of each sky effect's signature (stated magnitude) the attitudes alone, and the attitudes with
    the camera, absorb (rms px before and after projection)."""
    out = []
    n_cam = len(base.fit.free) - 3 * len(frames)
    att_only = replace(base.fit, jac=base.fit.jac[:, n_cam:])
    for e in sky:
        cols = signature(base, frames, None, e)[0]
        a = detectability(replace(base, fit=att_only), frames, cols, alpha, family)
        b = detectability(base, frames, cols, alpha, family)
        out.append({"effect": e.id, "stated": {e.param: e.stated}, "signature_rms_px": a["signature_rms_px"],
                    "after_attitudes_rms_px": a["unabsorbed_rms_px"], "after_attitudes_and_camera_rms_px": b["unabsorbed_rms_px"],
                    "power_max": b["power_max"]})
    return out


def _cause(chosen: Scored[SkyModel, SkyModel], tests: list[dict]) -> dict:
    c, log_adj = chosen.candidate, chosen.log_p_adjusted
    eid, cs, prev, dof, cv0, cv1 = c.effect, c.stage, chosen.current.stage, c.dof, chosen.current.cv, c.cv
    fit = cs.fit
    params = {}
    units = {n: s.unit for n, s in zip(cs.camera.model.layout.keys, cs.camera.model.layout.specs)}
    units.update({e.key: e.unit for e in cs.sky})
    for k, v, s in zip(fit.names, fit.values, fit.sigma):
        if k.startswith(eid + "."):
            params[k.split(".", 1)[1]] = {"value": float(v), "sigma": float(s), "unit": units.get(k, units.get(f"{k}[1]", ""))}
    d = prev.fit.chi2 - fit.chi2
    evidence = (f"Δχ² = {d:.1f} on {dof} dof, adjusted p = {np.exp(log_adj):.2g} (log10 {log_adj / np.log(10):.1f}); "
                f"held-out pair rms {cv0['pair_rms_arcsec']:.3f} → {cv1['pair_rms_arcsec']:.3f} arcsec "
                f"(gain {cv1['gain_arcsec']:.3f} ± {cv1['gain_jackknife_arcsec']:.3f} jackknife)")
    match = [t for t in tests if t["variable"] == EVIDENCE_VARIABLE.get(eid)]
    if match:
        evidence += f"; base-model residuals vs {match[0]['variable']}: p = {match[0]['p_value']:.2g}"
    return {"effect": eid, "settings": {}, "parameters": params, "evidence": evidence, "delta_chi2": d, "dof": dof,
            "p_adjusted": float(np.exp(log_adj)),
            "gain": {"residual_rms_px": [prev.fit.residual_rms_px(), fit.residual_rms_px()],
                     "chi2_dof": [prev.fit.chi2_dof, fit.chi2_dof],
                     "heldout_pair_rms_arcsec": [cv0["pair_rms_arcsec"], cv1["pair_rms_arcsec"]],
                     "heldout_gain_arcsec": cv1["gain_arcsec"], "heldout_gain_jackknife_arcsec": cv1["gain_jackknife_arcsec"],
                     "heldout_splits_improved": int(sum(b["pair_rms_arcsec"] < a["pair_rms_arcsec"]
                                                        for a, b in zip(cv0["splits"], cv1["splits"])))}}
