"""Where the held-out pair error exceeds its noise floor on the six sky frames (issue 15; docs/sky.md).

Hipparcos 2 stars, PSF shape per frame, gain from the backgrounds. Prints, from the held-out residuals of
the model with the pixel phase and the three sky effects (leave one frame out):

- residual RMS against the centroid σ in classes of σ, and the pulls with 0.04 px added;
- per frame, the v-scale minus the u-scale of a linear field fitted to the held-out residuals of the model
  with the pixel phase alone (refraction's signature, 1e-4);
- the held-out gain (± jackknife) of refraction and of aberration, each with and without the other in the model
  (pixel phase and proper motion always in): does a joint, backward step keep refraction?
- per frame, the PSF shape's widths at the field's median (does the plate-scale anomaly follow a focus change?);
- the pull spread of synthetic stars (pixel-integrated Gaussian, σ 0.55 px) injected into the real frames
  and measured by the pipeline: is the centroid σ (Cramér–Rao bound) right on the real backgrounds?
- two trial refinements of the pixel-phase S-curve, not catalogue effects (docs/conventions.md §8 fixes
  ``centroid_pixel_phase`` to amp_u, amp_v): an amplitude that grows with the frame's PSF width at the star and
  a second harmonic sin(4π frac(u)); each in place of the catalogue's S-curve, on top of the pixel phase and
  proper motion and on top of all four effects: held-out pair RMS, noise floor, ratio, held-out gain ±
  jackknife over the catalogue S-curve, and refraction's (and aberration's) held-out gain after the trial term;
  the same for the S-curve's phase offset cos 2πu, its third harmonic sin 6πu and their combinations with the
  second harmonic (the added term's gain over the trial without it too, and the gain of each sky effect but
  refraction dropped in turn from the model with the trial term: a backward step);
- Alt60_Azi45's stretch along v (``--stretch-only``, or the end of the full run): refraction with one R0 per frame (a
  temperature and pressure of each frame's own), each held-out frame's R0 fitted on one half of its stars and its
  pairs taken within the other half (a held-out test of a per-frame parameter), against one R0 and none under the
  same protocol; each frame's altitude from the fitted zenith, and refraction's held-out gain with Alt60_Azi45's
  altitude moved to 75° and 90° (refraction only compresses along the vertical, by R0 cot² h; 90° is the least).

    .venv/bin/python benchmarks/bench_sky_excess.py [--data ../shared/data/sky] [--trials-only | --stretch-only]
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
GEOMETRY = (0.0069, (1024, 768))


class StarWidths:
    """The PSF shape's widths σ_u, σ_v (px) of each matched star, from its frame's PSF field at its measured
    centroid, and their medians over all stars. A measurement hook sees only the predicted centroids of one
    frame's stars (the fit projects frame by frame): the frame is the one whose measured centroids lie
    nearest them (median distance), each star the nearest of that frame's."""

    def __init__(self, frames) -> None:
        self.uv = [np.column_stack([f.u, f.v]) for f in frames]
        self.widths = [f.table.psf_field(f.u, f.v) for f in frames]
        self.median = np.median(np.concatenate(self.widths), axis=0)

    def at(self, uv: np.ndarray) -> np.ndarray:
        """σ (n, 2) px minus the medians, for the predicted centroids ``uv`` (n, 2) px of one frame's stars."""
        nearest = [np.argmin(np.sum((uv[:, None] - m[None]) ** 2, axis=2), axis=1) for m in self.uv]
        k = int(np.argmin([np.median(np.linalg.norm(uv - m[j], axis=1)) for m, j in zip(self.uv, nearest)]))
        return self.widths[k][nearest[k]] - self.median


# the trial S-curve's terms beyond amp sin 2πu: name -> (harmonic n, sin or cos of n 2π frac(u)); "slope" multiplies
# its column by σ − median σ (the frame's PSF width at the star)
TRIAL_TERMS = {"slope": (1, "sin"), "h2": (2, "sin"), "c1": (1, "cos"), "h3": (3, "sin")}


def pixel_phase_trial(widths: StarWidths | None, terms: tuple[str, ...] = ()):
    """A trial S-curve in place of ``centroid_pixel_phase`` (not a catalogue effect; an ``Effect`` with the hook
    ``measure``): ``u_meas = u + amp_u sin(2πu) + Σ_t t_u col_t(u)``, likewise v (px), the terms ``terms`` of
    :data:`TRIAL_TERMS`: ``slope`` (σ_u − median σ_u) sin 2πu (px per px of width; σ from ``widths``), ``h2``
    sin 4πu, ``c1`` cos 2πu (a phase offset of the S-curve), ``h3`` sin 6πu."""
    from metrostand.plugins.effects.common import spec
    from metrostand.plugins.multifov.model import Effect, Tangent

    names = ["amp_u", "amp_v"] + [f"{t}_{a}" for t in terms for a in "uv"]
    columns = [("amp", 1, "sin")] + [(t, *TRIAL_TERMS[t]) for t in terms]

    class PixelPhaseTrial(Effect):
        id = "pixel_phase_trial"
        global_params = tuple(spec(n, "px", 1e-3, n) for n in names)

        def measure(self, ctx, uv):
            p = {n: ctx.param(n, self) for n in names}
            x = 2 * np.pi * (uv.value - np.floor(uv.value))
            dsig = widths.at(uv.value) if "slope" in terms else np.ones_like(x)
            shift, dshift = np.zeros_like(x), np.zeros_like(x)  # the term sum and its derivative along u (v)
            cols = {}
            for name, n, fn in columns:
                k = np.array([p[f"{name}_u"].value, p[f"{name}_v"].value], float)
                scale = dsig if name == "slope" else 1.0
                col = scale * (np.sin(n * x) if fn == "sin" else np.cos(n * x))
                shift += k * col
                dshift += k * scale * 2 * np.pi * n * (np.cos(n * x) if fn == "sin" else -np.sin(n * x))
                cols[name] = col
            d = None
            if ctx.want_d:
                if uv.d is not None:
                    d = uv.d * (1.0 + dshift)[:, :, None]
                if p["amp_u"].d is not None:
                    d = np.zeros(uv.value.shape + (ctx.width,)) if d is None else d
                    for name, col in cols.items():
                        for axis, tag in enumerate("uv"):
                            d[:, axis] += col[:, axis, None] * p[f"{name}_{tag}"].d
            return Tangent(uv.value + shift, d)

    return PixelPhaseTrial()


def held_out(frames, camera_ids, sky):
    """Per frame: the held-out fit (camera and effects from the other frames)."""
    from metrostand.plugins.diagnosis.diagnose import registry_effects
    from metrostand.plugins.sky.calibrate import SkyCamera, fit_sky, initial_camera
    from metrostand.plugins.sky.diagnosis import evaluate_frame, fit_stage

    factories = registry_effects()
    camera = SkyCamera(*GEOMETRY)
    base = fit_sky(frames, camera, initial_camera(camera, 35.0))
    out = []
    for k, held in enumerate(frames):
        stage = fit_stage([f for j, f in enumerate(frames) if j != k], *GEOMETRY, [factories[e]() for e in camera_ids], sky, base)
        out.append(evaluate_frame(stage, held, stage.fit.sigma0_px))
    return out


def excess_by_sigma(frames, fits) -> None:
    r = np.concatenate([ev.residuals[0] for ev in fits])
    s = np.concatenate([f.sigma[ev.kept[0]] for f, ev in zip(frames, fits)])
    print(f"{'centroid σ px':>14s} {'stars':>5s} {'rms':>7s} {'σ rms':>7s} {'ratio':>6s} {'excess':>7s} {'pull, 0.04 px added':>20s}")
    for lo, hi in zip([0, 0.02, 0.04, 0.06, 0.08, 0.1, 0.15, 0.2], [0.02, 0.04, 0.06, 0.08, 0.1, 0.15, 0.2, 1.0]):
        b = (s >= lo) & (s < hi)
        if b.sum() < 3:
            continue
        ms, ss = np.mean(r[b] ** 2), np.mean(s[b] ** 2)
        pull = np.std(r[b] / np.sqrt(s[b, None] ** 2 + 0.04**2))
        print(f"{lo:6.2f}–{hi:<6.2f} {b.sum():5d} {np.sqrt(ms):7.3f} {np.sqrt(ss):7.3f} {np.sqrt(ms / ss):6.2f} "
              f"{np.sqrt(max(ms - ss, 0)):7.3f} {pull:20.2f}")


def anisotropy(frames, fits) -> None:
    for f, ev in zip(frames, fits):
        m = ev.kept[0]
        x, y, r = f.u[m] - 512, f.v[m] - 384, ev.residuals[0]
        w = np.sqrt(1 / (f.sigma[m] ** 2 + 0.06**2))[:, None]
        a = np.column_stack([x, y, np.ones_like(x)]) * w
        cu, cv = (np.linalg.lstsq(a, r[:, i] * w[:, 0], rcond=None)[0] for i in range(2))
        sig = np.sqrt(2 * np.linalg.inv(a.T @ a)[1, 1])
        print(f"{f.name:46s} v-scale − u-scale {1e4 * (cv[1] - cu[0]):+6.2f} ± {1e4 * sig:.2f} (1e-4)")


def joint_gains(frames, base, sky) -> None:
    from metrostand.plugins.diagnosis.diagnose import registry_effects
    from metrostand.plugins.sky.diagnosis import cross_validate, fit_stage, heldout_gain

    phase, by_id = registry_effects()["centroid_pixel_phase"], {e.id: e for e in sky}

    def cv(ids):
        return cross_validate(frames, lambda train: fit_stage(train, *GEOMETRY, [phase()], [by_id[i] for i in ids], base))

    pm, pm_r, pm_a = cv(["proper_motion"]), cv(["proper_motion", "atmospheric_refraction"]), cv(["proper_motion", "stellar_aberration"])
    full = cv(["proper_motion", "atmospheric_refraction", "stellar_aberration"])
    for before, after, what in ((pm, pm_r, "refraction | pixel phase, proper motion"), (pm_a, full, "refraction | ... + aberration"),
                                (pm, pm_a, "aberration | pixel phase, proper motion"), (pm_r, full, "aberration | ... + refraction")):
        print(f"{what:42s} {gain_text(before, after)}")


def gain_text(before: dict, after: dict) -> str:
    """The held-out gain of ``after`` over ``before`` (two cross-validations) ± jackknife, and per frame (arcsec)."""
    from metrostand.plugins.sky.diagnosis import heldout_gain

    gain, jackknife = heldout_gain(before, after)
    per_frame = ", ".join(f"{p['pair_rms_arcsec'] - q['pair_rms_arcsec']:+.2f}" for p, q in zip(before["splits"], after["splits"]))
    return f"held-out gain {gain:.3f} ± {jackknife:.3f}″ (per frame {per_frame})"


def phase_trials(frames, base, sky) -> None:
    """The trial S-curves in place of the catalogue's, each on top of (pixel phase, proper motion) and of all four
    effects, fitted with the camera on five frames and evaluated on the sixth (the diagnosis' cross-validation)."""
    from metrostand.plugins.diagnosis.diagnose import registry_effects
    from metrostand.plugins.sky.diagnosis import cross_validate, fit_stage

    by_id, widths = {e.id: e for e in sky}, StarWidths(frames)
    catalogue = registry_effects()["centroid_pixel_phase"]
    print(f"PSF width medians over the {sum(f.u.size for f in frames)} matched stars: σ_u {widths.median[0]:.3f}, "
          f"σ_v {widths.median[1]:.3f} px")
    trials = {"catalogue S-curve (amp_u, amp_v)": lambda: catalogue(),
              "(a) amplitude + slope × (σ − median σ)": lambda: pixel_phase_trial(widths, ("slope",)),
              "(b) + second harmonic sin 4πu": lambda: pixel_phase_trial(None, ("h2",)),
              "(a) + (b)": lambda: pixel_phase_trial(widths, ("slope", "h2")),
              "(c) + phase offset cos 2πu": lambda: pixel_phase_trial(None, ("c1",)),
              "(d) + third harmonic sin 6πu": lambda: pixel_phase_trial(None, ("h3",)),
              "(b) + (c) + (d)": lambda: pixel_phase_trial(None, ("h2", "c1", "h3")),
              "(b) + (c)": lambda: pixel_phase_trial(None, ("h2", "c1"))}

    nested = {"(b) + (c)": "(b) + second harmonic sin 4πu", "(b) + (c) + (d)": "(b) + (c)"}

    def stage(what, ids, train):
        return fit_stage(train, *GEOMETRY, [trials[what]()], [by_id[i] for i in ids], base)

    done: dict[tuple, dict] = {}

    def cv(what, ids):
        key = (what, tuple(sorted(ids)))
        if key not in done:
            done[key] = cross_validate(frames, lambda train: stage(what, ids, train))
        return done[key]

    refraction, aberration = "atmospheric_refraction", "stellar_aberration"
    for context, ids in (("pixel phase, proper motion", ["proper_motion"]),
                         ("all four effects", ["proper_motion", refraction, aberration])):
        print(f"-- on top of {context} (the catalogue S-curve replaced by the trial)")
        without = [i for i in ids if i != refraction]
        for what in trials:
            after, reference = cv(what, ids), cv(next(iter(trials)), ids)
            fit = stage(what, ids, frames).fit
            params = ", ".join(f"{n.split('.', 1)[1]} {v:+.4f} ± {sg:.4f}" for n, v, sg in zip(fit.names, fit.values, fit.sigma)
                               if n.split(".", 1)[0] in ("pixel_phase_trial", "centroid_pixel_phase"))
            print(f"{what}: held-out pair rms {after['pair_rms_arcsec']:.3f}″, noise floor {after['noise_floor_pair_rms_arcsec']:.3f}″, "
                  f"ratio {after['to_noise_floor']:.3f}, {after['stars']} stars" + ("" if after is reference else f"; {gain_text(reference, after)}"))
            print(f"    fitted on all six frames: {params}")
            if what in nested:  # the added term's own gain, over the trial without it
                print(f"    over {nested[what]}: {gain_text(cv(nested[what], ids), after)}")
            print(f"    refraction after it: {gain_text(cv(what, without), cv(what, without + [refraction]))}")
            if aberration not in ids:  # the forward selection's other candidate after the pixel phase and proper motion
                other = cv(what, ids + [aberration])
                print(f"    aberration after it: {gain_text(after, other)}; ratio with it {other['to_noise_floor']:.3f}")
            for drop in (i for i in ("stellar_aberration", "proper_motion") if i in ids):  # a backward step: each
                print(f"    {drop.replace('_', ' ')} after it (the others in): "  # other sky effect dropped in turn
                      f"{gain_text(cv(what, [i for i in ids if i != drop]), after)}")


def psf_widths(frames) -> None:
    for f in frames:
        pf = f.table.psf_field
        gv, gu = np.mgrid[80:700:76, 100:930:103]
        s = np.median(pf(gu.ravel().astype(float), gv.ravel().astype(float)), axis=0)
        print(f"{f.name:46s} σ_u {s[0]:.3f} σ_v {s[1]:.3f} px, v/u {s[1] / s[0]:.3f}")


def injected_pulls(frames, fluxes=(120.0, 200.0, 400.0, 1500.0), psf_sigma=0.55, gain=2.82, seed=1) -> None:
    import cv2

    from metrostand.plugins.imaging.image import read_image
    from metrostand.plugins.imaging.pipeline import PipelineConfig, measure_frames
    from metrostand.plugins.imaging.simulate import render_stars

    rng = np.random.default_rng(seed)
    images, truth = [], []
    for f in frames:
        im = read_image(f.path)
        h, w = im.shape
        gv, gu = np.mgrid[20:h - 20:24, 20:w - 20:24]
        u, v = gu.ravel() + rng.uniform(-0.5, 0.5, gu.size), gv.ravel() + rng.uniform(-0.5, 0.5, gu.size)
        near = cv2.dilate((f.table.detections.labels > 0).astype(np.uint8), np.ones((13, 13), np.uint8)).astype(bool)
        free = ~near[np.round(v).astype(int), np.round(u).astype(int)]  # away from the real sources
        u, v = u[free], v[free]
        flux = rng.choice(fluxes, u.size)
        signal = render_stars(im.shape, u, v, flux, psf_sigma)
        data = np.round(im.data + signal + rng.normal(0, 1, signal.shape) * np.sqrt(signal / gain))
        images.append(dataclasses.replace(im, data=np.clip(data, 0, 2**im.bits - 1)))
        truth.append((u, v, flux))
    err, sig, fl = [], [], []
    for t, (u, v, flux) in zip(measure_frames(images, PipelineConfig(gain="auto", psf_shape="frame")), truth):
        c, ok = t.psf, t.usable("psf")
        d = np.hypot(c.u[ok][None, :] - u[:, None], c.v[ok][None, :] - v[:, None])
        j = np.argmin(d, 1)
        found = d[np.arange(u.size), j] < 1.5
        err.append(np.column_stack([c.u[ok][j] - u, c.v[ok][j] - v])[found])
        sig.append(np.column_stack([c.sigma_u[ok][j], c.sigma_v[ok][j]])[found])
        fl.append(flux[found])
    err, sig, fl = (np.concatenate(a) for a in (err, sig, fl))
    for x in fluxes:
        b = fl == x
        z = err[b] / sig[b]
        pull, robust = np.std(z, axis=0), 1.4826 * np.median(np.abs(z))
        print(f"flux {x:6.0f} ADU: {b.sum():5d} stars, error RMS {np.sqrt(np.mean(err[b] ** 2)):.4f} px, "
              f"reported σ {np.sqrt(np.mean(sig[b] ** 2)):.4f} px, pull std u {pull[0]:.3f} v {pull[1]:.3f}, "
              f"robust {robust:.3f}, beyond 4σ {np.mean(np.abs(z) > 4):.4f} (Gaussian 0.0001)")


# -- Alt60_Azi45's stretch along v: a refraction constant of each frame's own, or a wrong altitude --------------
MATCH_ARRAYS = ("source", "star", "u", "v", "sigma", "s", "mag", "ids")


def split_halves(frames, sky):
    """Each frame's stars in two halves, alternately in order of catalogue magnitude (both span the field and the
    brightness range), as frames named ``name#A``, ``name#B``; and ``sky`` with the halves' fields added."""
    picks = {f.name: [np.sort(np.argsort(f.mag, kind="stable")[i::2]) for i in (0, 1)] for f in frames}
    parts = {f.name: [dataclasses.replace(f, name=f"{f.name}#{t}", **{k: getattr(f, k)[m] for k in MATCH_ARRAYS})
                      for m, t in zip(picks[f.name], "AB")] for f in frames}
    halves = {f"{n}#{t}": (n, m) for n, ms in picks.items() for m, t in zip(ms, "AB")}
    return parts, [dataclasses.replace(e, fields={**e.fields, **{h: e.fields[n][m] for h, (n, m) in halves.items()}}) for e in sky]


def own_refraction(refr, name: str):
    """Refraction acting on frame ``name`` (and its halves) only: that frame's own R0 (its own temperature and
    pressure), a parameter of its own."""
    fields = {n: F if n.split("#")[0] == name else np.zeros_like(F) for n, F in refr.fields.items()}
    return dataclasses.replace(refr, id=f"atmospheric_refraction[{name}]", fields=fields)


def half_cv(frames, parts, make, own=None) -> dict:
    """Leave one frame out, each held-out frame's pairs taken within its halves: the model ``make(train)`` fixed, the
    attitude re-solved on the evaluated half. ``own`` (frame name → its own refraction): that frame's R0 is fitted
    first on the *other* half (with its attitude; camera and other effects fixed) — a held-out test of a per-frame
    parameter. Returns the :func:`cross_validate` keys :func:`heldout_gain` needs, and the held-out R0 (rad, σ)."""
    from metrostand.plugins.sky.calibrate import fit_sky, pooled_pairs, weighted_rms
    from metrostand.plugins.sky.diagnosis import SkyStage, evaluate_frame

    rows, fits, r0 = [], [], {}
    for k, held in enumerate(frames):
        stage = make([f for j, f in enumerate(frames) if j != k])
        a, b = parts[held.name]
        evs = []
        for fit_half, eval_half in ((a, b), (b, a)):
            model = stage
            if own is not None:
                eff, trained = own[held.name], [v for n, v in zip(stage.fit.names, stage.fit.values) if n.endswith("].R0")]
                sky = stage.sky + [eff]
                fit = fit_sky([fit_half], stage.camera, np.r_[stage.fit.values, np.mean(trained)], sky=sky, free=[eff.key],
                              sigma0=stage.fit.sigma0_px)
                model = SkyStage(stage.camera, sky, fit)
                r0.setdefault(held.name, []).append((fit.values[-1], fit.sigma[-1]))
            evs.append(evaluate_frame(model, eval_half, stage.fit.sigma0_px))
        fits += evs
        n = sum(ev.pair_errors_arcsec[0].size for ev in evs)
        rows.append({"held_out": held.name, "weight": n, "stars": sum(int(ev.kept[0].sum()) for ev in evs),
                     "pair_rms_arcsec": float(np.sqrt(sum(np.sum(ev.pair_errors_arcsec[0] ** 2) for ev in evs) / n))})
    errors, noise, weights = pooled_pairs(fits)
    rms, floor = weighted_rms(errors, weights), weighted_rms(noise, weights, squared=True)
    return {"splits": rows, "pair_rms_arcsec": rms, "noise_floor_pair_rms_arcsec": floor, "to_noise_floor": rms / floor,
            "stars": sum(r["stars"] for r in rows), "heldout_r0": r0}


def per_frame_refraction(frames, base, sky) -> None:
    """Refraction with one R0 per frame (a frame-specific temperature and pressure) against one R0 for all and against
    none, each held-out frame's R0 fitted on one half of its stars and tested on the other (:func:`half_cv`)."""
    from metrostand.plugins.diagnosis.diagnose import registry_effects
    from metrostand.plugins.sky.calibrate import ARCSEC
    from metrostand.plugins.sky.diagnosis import fit_stage

    parts, sky = split_halves(frames, sky)
    phase, by_id = registry_effects()["centroid_pixel_phase"], {e.id: e for e in sky}
    refr = by_id["atmospheric_refraction"]
    own = {f.name: own_refraction(refr, f.name) for f in frames}
    every = fit_stage(frames, *GEOMETRY, [phase()], [by_id["proper_motion"]] + list(own.values()), base).fit
    print("R0 per frame, fitted with the camera on all six frames (pixel phase, proper motion): "
          + ", ".join(f"{n.split('[')[1].split('_Try')[0].split('_', 1)[1]} {v / ARCSEC:+.1f} ± {s / ARCSEC:.1f}″"
                      for n, v, s in zip(every.names, every.values, every.sigma) if n.endswith("].R0")))
    for context, ids in (("pixel phase, proper motion", ["proper_motion"]),
                         ("pixel phase, proper motion, aberration", ["proper_motion", "stellar_aberration"])):
        common = [by_id[i] for i in ids]

        def make(extra):
            return lambda train: fit_stage(train, *GEOMETRY, [phase()], common + extra(train), base)

        none = half_cv(frames, parts, make(lambda train: []))
        one = half_cv(frames, parts, make(lambda train: [refr]))
        each = half_cv(frames, parts, make(lambda train: [own[f.name] for f in train]), own)
        print(f"-- on top of {context}; pairs within each held-out frame's halves")
        for what, cv in (("no refraction", none), ("one R0", one), ("R0 per frame", each)):
            print(f"{what:14s}: held-out pair rms {cv['pair_rms_arcsec']:.3f}″, noise floor {cv['noise_floor_pair_rms_arcsec']:.3f}″, "
                  f"ratio {cv['to_noise_floor']:.3f}, {cv['stars']} stars")
        print("    held-out R0 per frame (fitted on one half, used on the other): " + "; ".join(
            f"{n.split('_Try')[0].split('_', 1)[1]} " + ", ".join(f"{v / ARCSEC:+.0f} ± {s / ARCSEC:.0f}" for v, s in r)
            for n, r in each["heldout_r0"].items()) + "″")
        print(f"    one R0 over none:       {gain_text(none, one)}")
        print(f"    R0 per frame over none: {gain_text(none, each)}")
        print(f"    R0 per frame over one:  {gain_text(one, each)}")


def altitude_shift(refr, frame, boresight: np.ndarray, zenith: np.ndarray, altitude_deg: float):
    """Refraction with ``frame``'s zenith tilted towards (away from) its boresight so that the boresight's altitude is
    ``altitude_deg`` (the roll kept); the other frames as they are."""
    z = zenith
    if altitude_deg >= 90.0:
        z2 = boresight
    else:
        t = boresight - (boresight @ z) * z
        t /= np.linalg.norm(t)
        dh = np.radians(altitude_deg) - np.arcsin(boresight @ z)
        z2 = np.cos(dh) * z + np.sin(dh) * t
    return dataclasses.replace(refr, fields={**refr.fields, frame.name: z2[None, :] / (frame.s @ z2)[:, None] - frame.s})


def wrong_altitude(frames, base, sky, site, name="Alt60_Azi45", altitudes=(75.0, 90.0)) -> None:
    """Each frame's altitude from the fitted zenith; then refraction's held-out gain (leave one frame out, pixel phase
    and proper motion in) with the frame ``name``'s altitude set to each of ``altitudes`` (deg)."""
    from metrostand.plugins.diagnosis.diagnose import registry_effects
    from metrostand.plugins.sky.diagnosis import cross_validate, fit_stage

    phase, by_id = registry_effects()["centroid_pixel_phase"], {e.id: e for e in sky}
    pm, refr = by_id["proper_motion"], by_id["atmospheric_refraction"]
    alt = {f.name: float(np.degrees(np.arcsin(base.attitudes[k][2] @ site.zenith(f.frame.time)))) for k, f in enumerate(frames)}
    print("altitude of the boresight from the fitted zenith (nominal + mount offset "
          f"{np.degrees(site.d_alt):+.2f}°): " + ", ".join(
              f"{f.name.split('_Try')[0].split('_', 1)[1]} {alt[f.name]:.2f}° ({f.frame.alt_deg + np.degrees(site.d_alt):.2f})" for f in frames))

    def cv(sky_effects):
        return cross_validate(frames, lambda train: fit_stage(train, *GEOMETRY, [phase()], sky_effects, base))

    none = cv([pm])
    k = next(i for i, f in enumerate(frames) if name in f.name)
    for h in (alt[frames[k].name],) + tuple(altitudes):
        moved = altitude_shift(refr, frames[k], base.attitudes[k][2], site.zenith(frames[k].frame.time), h)
        after = cv([pm, moved])
        print(f"{name} at altitude {h:.2f}°: held-out pair rms {after['pair_rms_arcsec']:.3f}″, ratio {after['to_noise_floor']:.3f}; "
              f"refraction {gain_text(none, after)}")


def main() -> None:
    from shared_data import SKY

    from metrostand.plugins.imaging.pipeline import PipelineConfig
    from metrostand.plugins.sky.calibrate import SkyCamera, fit_sky, initial_camera
    from metrostand.plugins.sky.catalog import default_catalog
    from metrostand.plugins.sky.identify import IdentifyConfig, identify_frames
    from metrostand.plugins.sky.workflow import estimate_site, sky_effects

    ap = argparse.ArgumentParser()
    ap.add_argument("--data", default=str(SKY))
    ap.add_argument("--trials-only", action="store_true", help="only the pixel-phase trial terms")
    ap.add_argument("--stretch-only", action="store_true", help="only Alt60_Azi45's stretch: R0 per frame, a wrong altitude")
    a = ap.parse_args()
    paths = sorted(str(p) for p in Path(a.data).glob("*.tiff"))
    frames = [f for f in identify_frames(paths, IdentifyConfig(fov_deg=11.4, fov_max_error_deg=1.14, catalog="hip2"),
                                         PipelineConfig(gain="auto", psf_shape="frame")) if f.ok]
    camera = SkyCamera(*GEOMETRY)
    base = fit_sky(frames, camera, initial_camera(camera, 35.0))
    site = estimate_site(frames, base)
    sky = sky_effects(frames, ["atmospheric_refraction", "proper_motion", "stellar_aberration"], site,
                      default_catalog().epoch_proper_motion)[0]
    if not (a.trials_only or a.stretch_only):
        print_diagnostics(frames, base, sky)
    if not a.stretch_only:
        print("\n== pixel-phase trial terms (not catalogue effects), fitted with the camera on five frames, evaluated on the sixth")
        phase_trials(frames, base, sky)
    if not a.trials_only:
        print("\n== Alt60_Azi45's stretch along v: refraction with one R0 per frame (held out within each frame's halves)")
        per_frame_refraction(frames, base, sky)
        print("\n== Alt60_Azi45's stretch along v: its altitude wrong? (refraction's held-out gain, leave one frame out)")
        wrong_altitude(frames, base, sky, site)


def print_diagnostics(frames, base, sky) -> None:
    """The sections before the trial terms (docs/sky.md, "Where the excess over the floor comes from")."""
    phase = held_out(frames, ["centroid_pixel_phase"], [])
    full = held_out(frames, ["centroid_pixel_phase"], sky)
    print(f"== held-out residuals, pixel phase + refraction + proper motion + aberration, {sum(int(e.kept[0].sum()) for e in full)} stars")
    excess_by_sigma(frames, full)
    print("\n== refraction's signature per frame (model with the pixel phase alone)")
    anisotropy(frames, phase)
    print("\n== a joint step: refraction and aberration, each with and without the other")
    joint_gains(frames, base, sky)
    print("\n== the PSF shape per frame (field median)")
    psf_widths(frames)
    print("\n== synthetic stars injected into the real frames, measured by the pipeline (PSF per frame, gain auto)")
    injected_pulls(frames)


if __name__ == "__main__":
    main()
