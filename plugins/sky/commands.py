"""``metrostand sky solve|calibrate|evaluate|centroid-accuracy``; imports stay inside the run functions."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from metrostand.errors import UserError, read_document
from metrostand.options import integer, number, output_file, output_folder
from metrostand.output import with_unit
from metrostand.plugins.diagnosis.selection import alpha_argument

CALIBRATION = "sky-calibration/1"  # the format sky calibrate writes and sky evaluate reads


def _write_json(doc: dict[str, Any], path: str) -> None:
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(json.dumps(doc, indent=1, allow_nan=False), encoding="utf-8")


def _add_identify_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("frames", nargs="+", help="frame files (TIFF, PNG, PGM, .npy)")
    p.add_argument("--method", choices=("psf", "moment"), default="psf", help="centroid method (default psf)")
    p.add_argument("--fov-deg", type=number(0, 180, low_open=True), help="horizontal field of view estimate for the plate solver")
    p.add_argument("--nsigma", type=number(0, low_open=True), default=5.0, help="detection threshold in noise σ (default 5)")
    p.add_argument("--catalog", choices=("solver", "hip2"), default="solver",
                   help="stars matched against: the plate solver's mag-8 database (default) or all of Hipparcos 2 "
                        "(1.4 × the stars, fainter; docs/sky.md)")
    p.add_argument("--psf-shape", choices=("star", "frame"), default="star",
                   help="PSF fit: one width fitted per star (default) or one shape per frame with a field term (docs/sky.md)")
    p.add_argument("--gain", type=_gain_argument, default=None,
                   help="e-/ADU for the stars' shot noise: a number, or 'auto' (estimated from the frames' backgrounds); "
                        "default none (background-limited)")


def _gain_argument(text: str) -> float | str:
    if text == "auto":
        return text
    try:
        return number(0, low_open=True)(text)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(f"expected 'auto' or a number > 0 (e-/ADU), got {text!r}") from None


def _identify(args: argparse.Namespace):
    from metrostand.plugins.imaging.pipeline import PipelineConfig

    from .identify import IdentifyConfig, identify_frames

    cfg = IdentifyConfig(method=args.method, fov_deg=args.fov_deg,
                         fov_max_error_deg=None if args.fov_deg is None else 0.1 * args.fov_deg, catalog=args.catalog)
    return identify_frames(args.frames, cfg, PipelineConfig(nsigma=args.nsigma, gain=args.gain, psf_shape=args.psf_shape))


def _finite(x: float) -> float | None:
    return None if x != x or x in (float("inf"), float("-inf")) else float(x)


def identification_document(frames) -> dict[str, Any]:
    """``sky-identification/1``: per frame its summary and matched stars (u, v, σ px; HIP id; mag; ICRS vector)."""
    out = []
    for f in frames:
        s = f.summary()
        s = {k: (_finite(v) if isinstance(v, float) else v) for k, v in s.items()}
        s["stars"] = [{"u_px": float(u), "v_px": float(v), "sigma_px": float(sg), "id": int(i), "mag": float(m),
                       "s": [float(c) for c in vec]}
                      for u, v, sg, i, m, vec in zip(f.u, f.v, f.sigma, f.ids, f.mag, f.s)]
        out.append(s)
    return {"format": "sky-identification/1", "frames": out}


def _print_table(frames, what: str) -> list:
    """Print the identification table; the solved frames, or a :class:`UserError` when none is (``what``: the task)."""
    print(f"{'frame':46s} {'status':16s} {'sources':>7s} {'matched':>7s} {'plate rms px':>12s}")
    for f in frames:
        rms = f"{f.plate_rms_px:12.3f}" if f.ok else " " * 12
        n = len(f.table) if f.table is not None else 0
        print(f"{f.name:46s} {f.status:16s} {n:7d} {f.source.size:7d} {rms}")
    solved = [f for f in frames if f.ok]
    if not solved:
        first = frames[0]
        what_failed = first.message if len(frames) == 1 else f"none of {len(frames)} frames solved (first: {first.message})"
        raise UserError(what_failed, hint=f"no frame solved, nothing to {what}: give readable star-field frames "
                        "(TIFF, PNG, PGM, .npy); --fov-deg and --nsigma help the solver")
    for f in frames:
        if not f.ok:
            print(f"    {f.message}", file=sys.stderr)
    return solved


def _solve_configure(p: argparse.ArgumentParser) -> None:
    _add_identify_options(p)
    p.add_argument("--json", type=output_file, help="write the sky-identification/1 document here")


def _solve_run(args: argparse.Namespace) -> int:
    frames = _identify(args)
    _print_table(frames, "solve")
    if args.json:
        _write_json(identification_document(frames), args.json)
    return 0


def _accuracy_configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("frames", nargs="+", help="real frames whose PSF width, background and noise the simulation copies")
    p.add_argument("--flux", type=number(0, low_open=True), action="append", help="star flux in ADU (repeatable; default 200 400 1000 3000 10000)")
    p.add_argument("--size", type=integer(16, 16384), default=1024, help="simulated frame side in px (default 1024)")
    p.add_argument("--gain", type=number(0, low_open=True), help="e-/ADU for shot noise, simulated and fitted (default: none, background-limited)")
    p.add_argument("--psf-shape", choices=("star", "frame"), default="star", help="PSF fit: width per star (default) or one shape per frame")
    p.add_argument("--json", type=output_file, help="write the rows here")


def _accuracy_run(args: argparse.Namespace) -> int:
    from metrostand.plugins.imaging.accuracy import centroid_accuracy, frame_statistics, markdown_table
    from metrostand.plugins.imaging.image import ImageReadError, read_image
    from metrostand.plugins.imaging.pipeline import PipelineConfig, measure_frames

    images, skipped = [], []
    for path in args.frames:
        try:
            images.append(read_image(path))
        except ImageReadError as exc:
            skipped.append(exc)
    if not images:
        raise UserError(str(skipped[0]) if len(skipped) == 1 else f"none of {len(skipped)} frames readable (first: {skipped[0]})",
                        hint="give real frames (TIFF, PNG, PGM, .npy) whose PSF, background and noise to copy")
    for exc in skipped:
        print(f"skipped: {exc}", file=sys.stderr)
    stats = frame_statistics(measure_frames(images))
    print(f"from {len(images)} frames: PSF sigma {stats.psf_sigma_px:.3f} px, background {stats.background_adu:.0f} ADU, "
          f"noise {stats.noise_adu:.2f} ADU, flux quantiles 10/50/90 % {', '.join(f'{q:.0f}' for q in stats.flux_quantiles_adu)} ADU")
    rows = centroid_accuracy(stats, args.flux or [200, 400, 1000, 3000, 10000], (args.size, args.size), gain=args.gain,
                             config=PipelineConfig(gain=args.gain, psf_shape=args.psf_shape))
    print(markdown_table(rows))
    if args.json:
        _write_json({"format": "sky-centroid-accuracy/1", "statistics": vars(stats) | {"flux_quantiles_adu": list(stats.flux_quantiles_adu)},
                     "rows": [r.as_dict() for r in rows]}, args.json)
    return 0


UNITS = {"f": "mm", "x0": "px", "y0": "px", "q1": "mm^-2", "q2": "mm^-4", "p1": "mm^-1", "p2": "mm^-1"}


def calibration_document(frames, fit, camera) -> dict[str, Any]:
    """``sky-calibration/1``: camera parameters with σ, per-frame attitude and errors, excluded frames."""
    from .calibrate import attitude_angles

    solved = [f for f in frames if f.ok]
    per_frame = []
    for k, f in enumerate(solved):
        ra, dec, roll = attitude_angles(fit.attitudes[k])
        r = fit.residuals[k]
        e = fit.pair_errors_arcsec[k]
        per_frame.append({
            "name": f.name, "matched": int(f.source.size), "used": int(fit.kept[k].sum()),
            "time": f.frame.time.isoformat() if f.frame and f.frame.time else None,
            "nominal_alt_deg": f.frame.alt_deg if f.frame else None, "nominal_az_deg": f.frame.az_deg if f.frame else None,
            "attitude": {"ra_deg": ra, "dec_deg": dec, "roll_deg": roll, "matrix": fit.attitudes[k].tolist(),
                         "sigma_arcsec": fit.attitude_sigma_arcsec[k].tolist()},
            "residual_rms_px": float(np.sqrt(np.mean(r**2))), "pair_rms_arcsec": float(np.sqrt(np.mean(e**2))),
            "pairs": int(e.size)})
    return {
        "format": CALIBRATION,
        "camera": {"pixel_pitch_mm": camera.pixel_pitch_mm, "image_size_px": list(camera.image_size_px),
                   "parameters": {n: {"value": float(v), "sigma": float(s), "unit": UNITS.get(n, "")}
                                  for n, v, s in zip(fit.names, fit.values, fit.sigma)},
                   "correlation": np.nan_to_num(fit.correlation).round(4).tolist()},
        "fit": {"sigma0_px": fit.sigma0_px, "chi2_dof": fit.chi2_dof, "dof": fit.dof, "iterations": fit.iterations,
                "residual_rms_px": fit.residual_rms_px(), "pair_rms_arcsec": fit.pair_rms_arcsec(),
                "stars": int(sum(int(m.sum()) for m in fit.kept)),
                "pairs": int(sum(e.size for e in fit.pair_errors_arcsec))},
        "frames": per_frame,
        "excluded": [{"name": f.name, "status": f.status, "message": f.message} for f in frames if not f.ok],
        "identification": [f.summary() | {"solution": {k: _finite(v) for k, v in f.summary()["solution"].items()}}
                            for f in frames],
    }


def _calibrate_configure(p: argparse.ArgumentParser) -> None:
    _add_identify_options(p)
    p.add_argument("--json", type=output_file, required=True, help="write the sky-calibration/1 document here")
    p.add_argument("--report", type=output_folder, help="write PNG plots and summary.md into this directory")
    p.add_argument("--pixel-pitch-mm", type=number(0, low_open=True), default=0.0069, help="detector pixel pitch (default 0.0069)")
    p.add_argument("--focal-mm", type=number(0, low_open=True), default=35.0, help="nominal focal length, the fit's start (default 35)")
    p.add_argument("--alpha", type=alpha_argument, default=0.01, help="family-wise significance of the effect selection (default 0.01)")
    p.add_argument("--pair-weights", action="store_true",
                   help="weight the pair statistics by each pair's expected error, so that faint stars do not dominate (docs/sky.md)")


def _calibrate_run(args: argparse.Namespace) -> int:
    from .report import consistency_line
    from .workflow import calibrate_and_diagnose, output_document

    frames = _identify(args)
    solved = _print_table(frames, "calibrate")
    h, w = solved[0].shape
    odd = [f.name for f in solved if f.shape != (h, w)]
    if odd:
        raise UserError(f"frames differ in size from {solved[0].name}: {', '.join(odd)}",
                        hint="calibrate one camera's frames (one image size) at a time")
    base, camera, site, diag = calibrate_and_diagnose(frames, args.pixel_pitch_mm, (w, h), args.focal_mm, args.alpha,
                                                      args.pair_weights)
    doc = output_document(frames, base, camera, site, diag)
    _write_json(doc, args.json)
    for name, p in doc["camera"]["parameters"].items():
        print(f"{name:3s} = " + with_unit(f"{p['value']:.6g} ± {p['sigma']:.2g}", p["unit"]))
    print(f"residual rms {doc['fit']['residual_rms_px']:.3f} px, pair rms {doc['fit']['pair_rms_arcsec']:.2f} arcsec, "
          f"sigma0 {doc['fit']['sigma0_px']:.3f} px over {doc['fit']['stars']} stars")
    print(consistency_line(doc))
    for c in doc["causes"]:
        pars = ", ".join(f"{k} = " + with_unit(f"{v['value']:.4g} ± {v['sigma']:.2g}", v["unit"]) for k, v in c["parameters"].items())
        provisional = " (provisional: does not survive the joint refit)" if c.get("provisional") else ""
        print(f"cause: {c['effect']}{provisional} ({pars}); {c['evidence']}")
    ext = doc["extended"]
    print(f"held-out pair rms (leave one frame out): base {doc['baseline']['heldout_pair_rms_arcsec']:.3f}, "
          f"extended {ext['heldout_pair_rms_arcsec']:.3f} arcsec, noise floor {ext['heldout_noise_floor_pair_rms_arcsec']:.3f} "
          f"(extended / floor {ext['heldout_to_noise_floor']:.3f}); unobservable: {', '.join(doc['unobservable']) or 'none'}")
    if args.report:
        from .report import write_report

        write_report(doc, base, frames, args.report, diag)
    return 0


def _evaluate_configure(p: argparse.ArgumentParser) -> None:
    _add_identify_options(p)
    p.add_argument("--model", required=True, help="OUT.json of 'sky calibrate'")
    p.add_argument("--json", type=output_file, required=True, help="write the sky-evaluation/1 document here")


def _evaluate_run(args: argparse.Namespace) -> int:
    from .workflow import evaluate

    hint = "give the OUT.json that 'metrostand sky calibrate' wrote"
    model = read_document(args.model, CALIBRATION, hint)[0]
    if "models" not in model:
        raise UserError("not a sky calibration (no 'models')", file=args.model, hint=hint)
    frames = _identify(args)
    _print_table(frames, "evaluate")
    model["source"] = str(args.model)
    try:
        doc = evaluate(frames, model)
    except ValueError as exc:
        raise UserError(str(exc), file=args.model, hint=hint) from None
    _write_json(doc, args.json)
    for r in doc["frames"]:
        print(f"{r['name']:46s} pair rms base {r['baseline']['pair_rms_arcsec']:.3f}, extended {r['extended']['pair_rms_arcsec']:.3f} arcsec")
    print(f"overall: base {doc['baseline']['pair_rms_arcsec']:.3f}, extended {doc['extended']['pair_rms_arcsec']:.3f} arcsec "
          f"over {doc['extended']['stars']} stars, {doc['extended']['pairs']} pairs; noise floor "
          f"{doc['noise_floor_pair_rms_arcsec']:.3f} arcsec (extended / floor {doc['extended_to_noise_floor']:.3f})")
    return 0


SUBCOMMANDS = {
    "calibrate": ("joint fit of one camera model and one attitude per frame to all matched stars, and its diagnosis",
                  _calibrate_configure, _calibrate_run),
    "evaluate": ("pair angular-distance errors of new frames with a calibrated model held fixed",
                 _evaluate_configure, _evaluate_run),
    "solve": ("detect, plate-solve and match each frame's stars to the catalogue", _solve_configure, _solve_run),
    "centroid-accuracy": ("measure both centroid methods on simulated frames like the given real ones",
                          _accuracy_configure, _accuracy_run),
}


def configure(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="sky_command", metavar="SUBCOMMAND", required=True)
    for name, (help_, conf, _) in SUBCOMMANDS.items():
        conf(sub.add_parser(name, help=help_, description=help_))


def run(args: argparse.Namespace) -> int:
    return SUBCOMMANDS[args.sky_command][2](args)
