"""``metrostand compare-methods`` (imports stay inside the run function)."""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from metrostand.hooks import Command
from metrostand.options import integer, number, output_file


def _configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("--geometry", default="paper3", choices=["paper3", "dual"], help="built-in sensor (default paper3)")
    p.add_argument("--trials", type=integer(1), default=20, help="trials: lab noise and one night each (default 20)")
    p.add_argument("--seed", type=integer(0), default=1)
    p.add_argument("--json", type=output_file, help="write the metrostand-compare-methods/1 document here")
    p.add_argument("--workers", type=integer(1), default=None, help="processes (default: all cores)")
    lab = p.add_argument_group("lab protocol (both methods)")
    lab.add_argument("--frames", type=integer(1), default=30, help="frames per point (default 30)")
    lab.add_argument("--half-width", type=number(0), default=4.0, help="grid half width, deg (default 4)")
    lab.add_argument("--step", type=number(0, low_open=True), default=0.25, help="grid step, deg (default 0.25)")
    lab.add_argument("--test-every", type=integer(0), default=5, help="every N-th point is a test point (default 5)")
    sky = p.add_argument_group("outfield (conventional method); see docs/compare-methods.md for the defaults' sources")
    sky.add_argument("--sky-frames", type=integer(1), default=20, help="sky frames (epochs), each seen by all FOVs (default 20)")
    sky.add_argument("--stars", type=integer(1), default=30, help="stars per FOV and frame (default 30)")
    sky.add_argument("--no-atmosphere", action="store_true", help="a vacuum: no refraction and no turbulence")
    sky.add_argument("--catalogue-mas", type=number(0), default=30.0, help="catalogue/proper-motion error per axis, mas (default 30)")
    sky.add_argument("--jitter", type=number(0), default=0.5, help="per-FOV common image motion per frame, arcsec 1σ per axis at the zenith (default 0.5)")
    sky.add_argument("--jitter-star", type=number(0), default=0.3, help="per-star image motion, arcsec (default 0.3)")
    sky.add_argument("--r0-assumed", type=number(), default=58.3, help="refraction constant the processing assumes, arcsec (default 58.3)")


def config_from_args(args: argparse.Namespace):  # -> methods.CompareConfig
    from .methods import CompareConfig, LabProtocol
    from .sky_sim import SkyErrors

    lab = LabProtocol(args.frames, args.half_width, args.step, args.test_every)
    sky = SkyErrors(frames=args.sky_frames, stars_per_fov=args.stars, atmosphere=not args.no_atmosphere,
                    catalogue_mas=args.catalogue_mas, jitter_common_arcsec=args.jitter, jitter_star_arcsec=args.jitter_star,
                    r0_assumed_arcsec=args.r0_assumed)
    return CompareConfig(args.geometry, args.trials, args.seed, lab, sky)


def _run(args: argparse.Namespace) -> int:
    from . import methods

    t = time.perf_counter()
    doc = methods.run(config_from_args(args), args.workers)
    doc["wall_seconds"] = time.perf_counter() - t
    print(methods.table_markdown(doc))
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(doc, indent=1, allow_nan=False), encoding="utf-8")
    print(f"{args.trials} trials in {doc['wall_seconds']:.1f} s" + (f" -> {args.json}" if args.json else ""))
    return 0


COMMANDS = [
    Command("compare-methods", "the paper's Table 3 in simulation: turntable method against the conventional "
            "two-step method (lab intrinsics + structure from simulated sky frames)", _configure, _run),
]
