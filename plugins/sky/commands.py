"""``metrostand sky solve`` (and the sub-commands that follow it); imports stay inside the run functions."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any


def _write_json(doc: dict[str, Any], path: str) -> None:
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(json.dumps(doc, indent=1, allow_nan=False), encoding="utf-8")


def _add_identify_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("frames", nargs="+", help="frame files (TIFF, PNG, PGM, .npy)")
    p.add_argument("--method", choices=("psf", "moment"), default="psf", help="centroid method (default psf)")
    p.add_argument("--fov-deg", type=float, help="horizontal field of view estimate for the plate solver")
    p.add_argument("--nsigma", type=float, default=5.0, help="detection threshold in noise σ (default 5)")


def _identify(args: argparse.Namespace):
    from metrostand.imaging.pipeline import PipelineConfig

    from .identify import IdentifyConfig, identify_frames

    cfg = IdentifyConfig(method=args.method, fov_deg=args.fov_deg,
                         fov_max_error_deg=None if args.fov_deg is None else 0.1 * args.fov_deg)
    return identify_frames(args.frames, cfg, PipelineConfig(nsigma=args.nsigma))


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


def _print_table(frames) -> None:
    print(f"{'frame':46s} {'status':16s} {'sources':>7s} {'matched':>7s} {'plate rms px':>12s}")
    for f in frames:
        rms = f"{f.plate_rms_px:12.3f}" if f.ok else " " * 12
        n = len(f.table) if f.table is not None else 0
        print(f"{f.name:46s} {f.status:16s} {n:7d} {f.source.size:7d} {rms}")
        if not f.ok:
            print(f"    {f.message}", file=sys.stderr)


def _solve_configure(p: argparse.ArgumentParser) -> None:
    _add_identify_options(p)
    p.add_argument("--json", help="write the sky-identification/1 document here")


def _solve_run(args: argparse.Namespace) -> int:
    frames = _identify(args)
    _print_table(frames)
    if args.json:
        _write_json(identification_document(frames), args.json)
    return 0 if any(f.ok for f in frames) else 1


def _accuracy_configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("frames", nargs="+", help="real frames whose PSF width, background and noise the simulation copies")
    p.add_argument("--flux", type=float, action="append", help="star flux in ADU (repeatable; default 200 400 1000 3000 10000)")
    p.add_argument("--size", type=int, default=1024, help="simulated frame side in px (default 1024)")
    p.add_argument("--gain", type=float, help="e-/ADU for shot noise (default: none, background-limited)")
    p.add_argument("--json", help="write the rows here")


def _accuracy_run(args: argparse.Namespace) -> int:
    from metrostand.imaging.accuracy import centroid_accuracy, frame_statistics, markdown_table
    from metrostand.imaging.image import ImageReadError, read_image
    from metrostand.imaging.pipeline import measure_frames

    images = []
    for path in args.frames:
        try:
            images.append(read_image(path))
        except ImageReadError as exc:
            print(f"skipped: {exc}", file=sys.stderr)
    if not images:
        print("no readable frame", file=sys.stderr)
        return 1
    stats = frame_statistics(measure_frames(images))
    print(f"from {len(images)} frames: PSF sigma {stats.psf_sigma_px:.3f} px, background {stats.background_adu:.0f} ADU, "
          f"noise {stats.noise_adu:.2f} ADU, flux quantiles 10/50/90 % {', '.join(f'{q:.0f}' for q in stats.flux_quantiles_adu)} ADU")
    rows = centroid_accuracy(stats, args.flux or [200, 400, 1000, 3000, 10000], (args.size, args.size), gain=args.gain)
    print(markdown_table(rows))
    if args.json:
        _write_json({"format": "sky-centroid-accuracy/1", "statistics": vars(stats) | {"flux_quantiles_adu": list(stats.flux_quantiles_adu)},
                     "rows": [r.as_dict() for r in rows]}, args.json)
    return 0


SUBCOMMANDS = {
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
