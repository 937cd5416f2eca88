"""``metrostand calibrate | export | simulate | montecarlo`` (imports stay inside the run functions).

Options that others extend: ``simulate`` builds its keyword arguments for
:func:`.simulate.simulate_dataset` in :func:`simulation_options` (hidden effects come from
``--effect id:param=value,...``, the track from the :class:`.track.TrackOptions` options).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from metrostand.hooks import Command
from metrostand.options import integer, integers, number, output_file, output_folder

from .names import LOSSES


def parse_effect(text: str) -> dict[str, Any]:
    """``id:name=value,name[fov]=value,...`` → ``{"id": id, name: value, name: {fov: value}}``; numbers, else YAML scalars."""
    import yaml

    eid, _, rest = text.partition(":")
    out: dict[str, Any] = {"id": eid.strip()}
    for item in filter(None, (s.strip() for s in rest.split(","))):
        key, eq, val = item.partition("=")
        if not eq:
            raise argparse.ArgumentTypeError(f"--effect {text!r}: expected name=value, got {item!r}")
        try:
            v: Any = float(val)
        except ValueError:
            v = yaml.safe_load(val)
        if key.endswith("]") and "[" in key:
            name, fov = key[:-1].split("[")
            out.setdefault(name, {})[int(fov)] = v
        else:
            out[key] = v
    return out


def _write_json(doc: dict[str, Any], path: str) -> None:
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(json.dumps(doc, indent=1, allow_nan=False), encoding="utf-8")


RUN_LOG_FORMAT = "runlog:star_sensor"  # the run logs calibrate and export read themselves (metrostand.formats)


def warner(command: str) -> Any:
    """A ``warn`` callback printing ``metrostand COMMAND: warning: ...`` on stderr."""
    return lambda text: print(f"metrostand {command}: warning: {text}", file=sys.stderr)


# -- calibrate --------------------------------------------------------------------------------------
SUSPECT_STATUS = 3  # calibrate's exit status when the result is written but fails its checks (.checks); 2: bad input
def _calibrate_configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("data", help="data set descriptor (.yaml) or run log (.mcap); the analysis follows its format")
    p.add_argument("--json", type=output_file, required=True, help="write the calibration document here (multifov-calibration/1, imu-calibration/1)")
    p.add_argument("--report", type=output_folder, help="write PNG plots and summary.md into this directory")
    p.add_argument("--effect", action="append", type=parse_effect, default=[], metavar="ID[:SETTING=VALUE,...]",
                   help="also fit this catalogue effect in stage 2 (repeatable)")
    p.add_argument("--fixed", action="append", default=[], metavar="KEY", help="hold this parameter at its start value")
    p.add_argument("--loss", default="linear", choices=LOSSES, help="stage-2 loss (default linear)")


def _calibrate_run(args: argparse.Namespace) -> int:
    from metrostand.formats import handler

    from .dataset import FORMAT

    other = handler("calibrate", args.data, FORMAT, RUN_LOG_FORMAT)  # another sensor type's data set or run log
    if other is not None:
        return other(args)
    from .dataset import load_any
    from .estimator import UndeterminedParametersError, calibrate
    from .simulate import build_effects

    ds = load_any(args.data, warn=warner("calibrate"))
    try:
        res = calibrate(ds, build_effects(args.effect), fixed=args.fixed, loss=args.loss)
    except UndeterminedParametersError as exc:
        raise exc.of(args.data) from None
    from .checks import check, headline

    doc = res.to_json_dict()
    doc["date"] = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    doc["checks"] = check(res, ds)
    _write_json(doc, args.json)
    if args.report:
        from .report import write_report

        write_report(res, args.report, ds, doc)
    flagged = headline(doc["checks"], args.data)
    if flagged:
        print(f"metrostand calibrate: {flagged}")
    m = doc["metrics"]
    print(f"{ds.name}: rms {m['residual_rms_px']:.4f} px, chi2/dof {m['chi2_dof']:.3f}, "
          f"solve {doc['solver']['solve_seconds'] * 1e3:.1f} ms -> {args.json}")
    if not m["linearity"]["reliable"]:
        from .report import linearity_line

        print(f"metrostand calibrate: warning: {linearity_line(m['linearity'])[2:]}", file=sys.stderr)
    return SUSPECT_STATUS if flagged else 0


# -- export -----------------------------------------------------------------------------------------
def _export_configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("run", help="run log (.mcap)")
    p.add_argument("directory", type=output_folder, help="write the data set here (multifov-dataset/1, or the format of the run's sensor type: imu-dataset/1)")


def _export_run(args: argparse.Namespace) -> int:
    from metrostand.formats import handler

    other = handler("export", args.run, own_run_log=RUN_LOG_FORMAT)  # a run log of another sensor type (its stand's device kinds)
    if other is not None:
        return other(args)
    from .dataset import dataset_from_runlog, write_dataset

    ds = dataset_from_runlog(args.run, warn=warner("export"))
    path = write_dataset(ds, args.directory)
    print(f"{len(ds.frames)} frames of {ds.summary()['points']} points -> {path}")
    return 0


# -- simulate ---------------------------------------------------------------------------------------
def _simulate_configure(p: argparse.ArgumentParser) -> None:
    from metrostand.registry import default_registry

    from .simulate import effects_help

    p.formatter_class = argparse.RawDescriptionHelpFormatter
    p.epilog = effects_help(default_registry().all("model_extensions"))
    p.add_argument("directory", type=output_folder, help="write the data set here")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--builtin", default="paper3", choices=["paper3", "dual"], help="built-in sensor (default paper3)")
    src.add_argument("--stand", help="stand file: nominal.multifov and the sim_multifov device's truth and effects")
    p.add_argument("--seed", type=integer(0), default=0)
    p.add_argument("--frames", type=integer(1), default=30, help="frames per point (default 30)")
    p.add_argument("--half-width", type=number(0), default=4.0, help="grid half width, deg (default 4)")
    p.add_argument("--step", type=number(0, low_open=True), default=0.25, help="grid step, deg (default 0.25)")
    p.add_argument("--test-every", type=integer(0), default=5, help="every N-th point is a test point (0: none; default 5)")
    p.add_argument("--inner-stations", type=integer(1), default=1, metavar="K",
                   help="inner-axis stations per FOV, 360/K deg apart, each with the whole grid (default 1)")
    p.add_argument("--order", default="zigzag", choices=["zigzag", "shuffled"], help="point order within a FOV")
    p.add_argument("--revisits", type=integer(0), default=0, metavar="N",
                   help="N points of each FOV measured again at the end of its sweep (default 0)")
    p.add_argument("--sigma", type=number(0), help="single-frame centroid noise, px (default: the nominal's)")
    p.add_argument("--effect", action="append", type=parse_effect, default=[], metavar="ID:PARAM=VALUE,...",
                   help="hide a catalogue effect in the simulation (repeatable)")
    p.add_argument("--name", default=None, help="data set name")


def simulation_options(args: argparse.Namespace) -> tuple[dict[str, Any], dict[str, Any], dict[str, Any]]:
    """(nominal block, truth, keyword arguments of simulate_dataset) from the parsed options."""
    from . import protocols
    from .nominal import of_stand
    from .simulate import build_effects
    from .track import TrackOptions

    effects = list(args.effect)
    if args.stand:
        from metrostand.errors import UserError
        from metrostand.validation import load_yaml

        stand = load_yaml(args.stand)[0]
        if not isinstance(stand, dict) or not isinstance(stand.get("devices"), dict):
            raise UserError("not a stand file (no 'devices' mapping)", file=args.stand, line=1,
                            hint="give a stand file such as procedures/stands/sim_paper_3fov.yaml")
        dev = next((d for d in stand.get("devices", {}).values() if d.get("plugin") == "sim_multifov"), None)
        settings = (dev or {}).get("settings", {})
        nominal, truth = protocols.builtin(settings.get("builtin", "paper3"))
        truth.update(settings.get("truth", {}))
        nominal.update(of_stand(stand) or {})
        effects = settings.get("effects", []) + effects
    else:
        nominal, truth = protocols.builtin(args.builtin)
    track = TrackOptions(half_width_deg=args.half_width, step_deg=args.step, inner_stations=args.inner_stations,
                         order=args.order, revisits=args.revisits, test_every=args.test_every, frames_per_point=args.frames)
    kwargs = {"track": track, "seed": args.seed, "sigma_px": args.sigma, "effects": build_effects(effects),
              "name": args.name or (Path(args.stand).stem if args.stand else args.builtin)}
    return nominal, truth, kwargs


def _simulate_run(args: argparse.Namespace) -> int:
    from .dataset import write_dataset
    from .simulate import simulate_dataset

    nominal, truth, kwargs = simulation_options(args)
    ds = simulate_dataset(nominal, truth, **kwargs)
    path = write_dataset(ds, args.directory)
    print(f"{len(ds.frames)} frames -> {path}")
    return 0


# -- montecarlo -------------------------------------------------------------------------------------
def _montecarlo_configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("--builtin", default="paper3", choices=["paper3", "dual"])
    p.add_argument("--frames", type=integers(1), default="10,20,30,40,50", help="frame counts per point, comma-separated")
    p.add_argument("--trials", type=integer(1), default=20, help="trials per frame count (default 20)")
    p.add_argument("--seed", type=integer(0), default=1)
    p.add_argument("--workers", type=integer(1), default=None, help="processes (default: all cores)")
    p.add_argument("--json", type=output_file, help="write the full summary here")
    p.add_argument("--table", help="write the Markdown table here")
    p.add_argument("--plot", type=output_file, help="write the PNG plot here")


def _montecarlo_run(args: argparse.Namespace) -> int:
    from . import montecarlo

    t = time.perf_counter()
    doc = montecarlo.run(args.builtin, args.frames, args.trials, args.seed, args.workers)
    doc["wall_seconds"] = time.perf_counter() - t
    table = montecarlo.table_markdown(doc)
    print(table)
    if args.json:
        _write_json(doc, args.json)
    if args.table:
        Path(args.table).write_text(table, encoding="utf-8")
    if args.plot:
        montecarlo.plot(doc, args.plot)
    print(f"{sum(s['trials'] for s in doc['summary'].values())} trials in {doc['wall_seconds']:.1f} s")
    return 0


COMMANDS = [
    Command("calibrate", "calibrate a sensor from a data set or run log (multi-FOV star sensor, or any format a plugin handles)",
            _calibrate_configure, _calibrate_run),
    Command("export", "write a run log's observations as a data set (multifov-dataset/1, or any sensor type a plugin handles)",
            _export_configure, _export_run),
    Command("simulate", "simulate the paper's protocol into a multifov-dataset/1 data set", _simulate_configure, _simulate_run),
    Command("montecarlo", "Monte Carlo of the calibration against frames per point (paper Figs. 6-7) with Cramér-Rao bounds",
            _montecarlo_configure, _montecarlo_run),
]
