"""``metrostand calibrate|diagnose`` for ``imu-dataset/1`` data and IMU run logs, ``metrostand export`` of IMU
run logs (data handlers), and ``metrostand imu import|simulate|allan|montecarlo`` (imports stay inside the run
functions)."""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

from metrostand.errors import UserError, read_document
from metrostand.hooks import Command, DataHandler
from metrostand.options import integer, number, output_file, output_folder

from .names import DATASET_FORMAT as FORMAT
from .names import DESIGNS, RUNLOG_FORMAT


def _write_json(doc: dict[str, Any], path: str | Path) -> None:
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(json.dumps(doc, indent=1, allow_nan=False), encoding="utf-8")


def _effects(specs: list[dict[str, Any]]) -> list[Any]:
    from .effects import EFFECTS

    out = []
    for s in specs:
        if s["id"] not in EFFECTS:
            raise UserError(f"--effect {s['id']}: not an IMU effect (known: {', '.join(sorted(EFFECTS))})")
        out.append(EFFECTS[s["id"]]())
    return out


# -- calibrate / diagnose on imu-dataset/1 or a run log ---------------------------------------------
def _load(path: str, command: str) -> tuple[Any, list[str]]:
    """:func:`.runlog.imu_data` of ``path``, its warnings as ``command``'s."""
    from metrostand.plugins.multifov.commands import warner

    from .runlog import imu_data

    return imu_data(path, warn=warner(command))


def calibrate_run(args: argparse.Namespace) -> int:
    from metrostand.plugins.multifov.estimator import UndeterminedParametersError

    from .calibrate import fit_dataset, to_json

    ds, held = _load(args.data, "calibrate")
    effects = _effects(getattr(args, "effect", []) or [])
    try:
        res = fit_dataset(ds, effects, fixed=getattr(args, "fixed", []) or held)
    except UndeterminedParametersError as exc:
        raise exc.of(ds.path, "add positions or rates that reveal them, or hold them with --fixed") from None
    from metrostand.plugins.multifov.commands import SUSPECT_STATUS

    from .checks import check, headline

    doc = to_json(ds, res, effects)
    doc["date"] = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    doc["checks"] = check(ds, res, effects)
    _write_json(doc, args.json)
    if getattr(args, "report", None):
        from .report import write_report

        write_report(ds, res, doc, args.report)
    flagged = headline(doc["checks"], args.data)
    if flagged:
        print(f"metrostand calibrate: {flagged}")
    m = doc["metrics"]
    print(f"{ds.name}: χ²/dof acc {m['chi2_dof']['acc']:.3f}, gyr {m['chi2_dof']['gyr']:.3f}; static specific force rms "
          f"{m['static_specific_force_rms_mps2']['cal']:.3g} m/s², solve {doc['solver']['solve_seconds'] * 1e3:.0f} ms -> {args.json}")
    return SUSPECT_STATUS if flagged else 0


def diagnose_run(args: argparse.Namespace) -> int:
    from .diagnose import ImuProblem, diagnose, summary_line

    ds, held = _load(args.data, "diagnose")
    result = diagnose(ImuProblem(ds, fixed=held), alpha=getattr(args, "alpha", 0.01))
    _write_json(result, args.json)
    if getattr(args, "report", None):
        from .report import write_diagnosis_report

        write_diagnosis_report(result, args.report)
    print(f"{summary_line(result)} -> {args.json}")
    return 0


def export_run(args: argparse.Namespace) -> int:
    """``metrostand export RUN.mcap DIR`` of an IMU run: its ``imu-dataset/1`` data set."""
    from metrostand.plugins.multifov.commands import warner

    from .dataset import write_dataset
    from .runlog import dataset_from_runlog

    ds = dataset_from_runlog(args.run, warn=warner("export"))
    path = write_dataset(ds, args.directory)
    s = ds.summary()
    print(f"{s['samples']} samples, {s.get('static', 0)} statics, {s.get('rate', 0)} rate segments -> {path}")
    return 0


DATA_HANDLERS = [DataHandler("calibrate", FORMAT, calibrate_run), DataHandler("diagnose", FORMAT, diagnose_run),
                 DataHandler("calibrate", RUNLOG_FORMAT, calibrate_run), DataHandler("diagnose", RUNLOG_FORMAT, diagnose_run),
                 DataHandler("export", RUNLOG_FORMAT, export_run)]


# -- metrostand imu ... -----------------------------------------------------------------------------
def _configure(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="imu_command", metavar="SUBCOMMAND", required=True)
    imp = sub.add_parser("import", help="a hand-held Ferraris session (imucal's layouts) as an imu-dataset/1 data set")
    imp.add_argument("session", help="CSV of samples (acc_x..gyr_z, optional n_samples, optional part column)")
    imp.add_argument("--sections", help="JSON of section ranges {x_p: {start, end}, ...} (else the CSV's part column)")
    imp.add_argument("--sample-rate-hz", type=number(0, low_open=True), required=True)
    imp.add_argument("--units", choices=["si", "counts"], default="si", help="si: m/s² and deg/s (default); counts: raw")
    imp.add_argument("--g", type=number(0, low_open=True), default=9.81, help="local gravity, m/s² (default 9.81, as imucal)")
    imp.add_argument("--serial", default="", help="the IMU's serial (sensor.serial, imu.md §5)")
    imp.add_argument("--out", type=output_folder, required=True, help="write DIR/dataset.yaml and DIR/samples.csv")
    sim = sub.add_parser("simulate", help="simulate a turntable procedure's IMU data set")
    sim.add_argument("directory", type=output_folder)
    sim.add_argument("--design", default="positions24_rates", choices=DESIGNS, help="orientations and rate segments "
                     "(default positions24_rates)")
    sim.add_argument("--seed", type=integer(0), default=0)
    sim.add_argument("--rate-hz", type=number(0, low_open=True), default=200.0)
    sim.add_argument("--static-s", type=number(0, low_open=True), default=10.0)
    sim.add_argument("--rate-s", type=number(0, low_open=True), default=5.0)
    sim.add_argument("--sigma-acc", type=number(0, low_open=True), default=0.005, help="white noise per sample, m/s²")
    sim.add_argument("--sigma-gyr", type=number(0, low_open=True), default=2e-4, help="white noise per sample, rad/s")
    sim.add_argument("--effect", action="append", default=[], metavar="ID:NAME=VALUE,...", help="hide a catalogue effect")
    al = sub.add_parser("allan", help="Allan deviation of a static record with the IEEE 952 noise terms")
    al.add_argument("data", help="imu-dataset/1 descriptor")
    al.add_argument("--segment", help="static segment (default: the longest)")
    al.add_argument("--calibration", help="imu-calibration/1 JSON: use calibrated outputs")
    al.add_argument("--json", type=output_file, required=True)
    al.add_argument("--plot", type=output_file, help="write the log-log plot here (PNG)")
    mc = sub.add_parser("montecarlo", help="Monte Carlo of the base fit against the Cramér-Rao bound")
    mc.add_argument("--trials", type=integer(1), default=4000, help="4000: the binomial σ of a coverage is 0.74 %%")
    mc.add_argument("--sigma-source", choices=["descriptor", "static_scatter"], default="descriptor",
                    help="the stated noise, or the noise estimated from the statics' scatter")
    mc.add_argument("--seed", type=integer(0), default=1)
    mc.add_argument("--workers", type=integer(1), default=None)
    mc.add_argument("--json", type=output_file)


def _run(args: argparse.Namespace) -> int:
    return {"import": _import, "simulate": _simulate, "allan": _allan, "montecarlo": _montecarlo}[args.imu_command](args)


def _import(args: argparse.Namespace) -> int:
    from .dataset import write_dataset
    from .importer import import_session

    if (Path(args.out) / "dataset.yaml").exists():
        raise UserError("holds a data set already (dataset.yaml), and import never overwrites one", file=args.out,
                        hint="give another --out, or remove the old data set first")
    ds = import_session(args.session, sample_rate_hz=args.sample_rate_hz, sections=args.sections, units=args.units,
                        g_mps2=args.g, serial=args.serial)
    path = write_dataset(ds, args.out)
    s = ds.summary()
    print(f"{s['samples']} samples, {s.get('static', 0)} statics, {s.get('rotation', 0)} turns -> {path}")
    return 0


def _simulate(args: argparse.Namespace) -> int:
    import numpy as np

    from metrostand.plugins.multifov.commands import parse_effect

    from .dataset import write_dataset
    from .simulate import Noise, design, simulate, true_parameters

    effects = [parse_effect(e) for e in args.effect]
    _effects(effects)
    truth = true_parameters(np.random.default_rng(args.seed))
    ds = simulate(design(args.design, static_s=args.static_s, rate_s=args.rate_s), truth, fs=args.rate_hz,
                  noise=(Noise(args.sigma_acc), Noise(args.sigma_gyr)), effects=effects, seed=args.seed,
                  name=Path(args.directory).name)
    path = write_dataset(ds, args.directory)
    print(f"{len(ds)} samples -> {path}")
    return 0


def _allan(args: argparse.Namespace) -> int:
    import numpy as np

    from .allan import allan_report, axis_line
    from .dataset import read_dataset
    from .model import BASE_NAMES

    ds = read_dataset(args.data)
    p = None
    if args.calibration:
        from .calibrate import FORMAT as CALIBRATION

        hint = f"give --calibration the {CALIBRATION} JSON of 'metrostand calibrate'"
        doc = read_document(args.calibration, CALIBRATION, hint)[0]
        missing = [k for k in BASE_NAMES if not isinstance(doc.get("parameters", {}).get(k), dict)]
        if missing:
            raise UserError(f"parameters: no {missing[0]} (and {len(missing) - 1} more of the base parameters)"
                            if len(missing) > 1 else f"parameters: no {missing[0]}", file=args.calibration, hint=hint)
        p = np.array([doc["parameters"][k]["value"] for k in BASE_NAMES])
    try:
        rep = allan_report(ds, args.segment, p)
    except ValueError as exc:
        raise UserError(str(exc), hint="give --segment a static segment of the data set, or none for its longest") from None
    _write_json(rep, args.json)
    if args.plot:
        from .report import plot_allan

        plot_allan(rep, args.plot)
    for name, a in rep["axes"].items():
        print(axis_line(name, a, rep["units"][name[:3]]))
    return 0


def _montecarlo(args: argparse.Namespace) -> int:
    from metrostand.progress import Progress

    from .montecarlo import run, table_markdown

    progress = Progress("imu montecarlo", "trials")
    progress.stage(f"Monte Carlo of the base fit, {args.sigma_source} noise", args.trials)
    try:
        doc = run(args.trials, args.seed, args.workers, {"sigma_source": args.sigma_source}, progress=progress)
    finally:
        progress.close()
    print(table_markdown(doc))
    if args.json:
        _write_json(doc, args.json)
    return 0


COMMANDS = [Command("imu", "IMU tools: import a Ferraris session, simulate, Allan deviation, Monte Carlo", _configure, _run)]
