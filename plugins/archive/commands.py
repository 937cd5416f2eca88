"""``metrostand archive add|list|verify|serve`` and ``metrostand history SERIAL`` (imports inside the run functions).

Exit statuses: 0 success; 2 bad input (unreadable file, bad URL, unknown serial); 3 ``verify`` found a
changed or vanished file, ``history`` flagged a change beyond k = 2 (a suspect result: look at it).
"""
from __future__ import annotations

import argparse

from metrostand.hooks import Command

EXIT_SUSPECT = 3


def _db(p: argparse.ArgumentParser) -> None:
    p.add_argument("--db", metavar="URL", help="SQLite file or SQLAlchemy URL (postgresql://user@host/db); "
                                              "default $METROSTAND_ARCHIVE or runs/archive.sqlite")


def _archive_configure(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="archive_command", metavar="SUBCOMMAND", required=True)
    add = sub.add_parser("add", help="register run logs, calibrations and certificates")
    add.add_argument("files", nargs="+", metavar="FILE",
                     help="run log (.mcap), calibration or uncertainty budget (.json), certificate (.pdf, .html)")
    _db(add)
    add.add_argument("--serial", help="the item's serial (when its run log has none, or for a calibration without a run log)")
    add.add_argument("--type", dest="sensor_type", help="the item's device kind for a calibration without a run log "
                                                         "(default from its format: star_sensor, imu)")
    add.add_argument("--run", metavar="RUN.mcap", help="the run log a calibration or certificate belongs to (default: the "
                                                       "run whose results folder holds it)")
    add.add_argument("--operator", help="who ran it (when the run log does not say)")
    for name, text in (("list", "list sensors, runs, calibrations and certificates"),
                       ("verify", "re-hash every registered file (run logs, calibrations, budgets, certificates, data "
                                  "sets); report changed or vanished ones")):
        _db(sub.add_parser(name, help=text))
    serve = sub.add_parser("serve", help="the archive as a read-only web page on localhost")
    _db(serve)
    serve.add_argument("--port", type=_port, default=8765, help="port on 127.0.0.1 (default 8765; 0: any free one)")


def _port(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = -1
    if not 0 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"expected a port number 0..65535, got {text!r}")
    return value


def _archive_run(args: argparse.Namespace) -> int:
    from .db import open_archive

    read_only = args.archive_command == "serve"
    archive = open_archive(args.db, read_only=read_only, create=args.archive_command == "add")
    try:
        return {"add": _add, "list": _list, "verify": _verify, "serve": _serve}[args.archive_command](archive, args)
    finally:
        archive.close()


def _add(archive, args: argparse.Namespace) -> int:  # noqa: ANN001
    from .ingest import add_file, registration_order

    with archive.session() as s, s.begin():  # all files or none
        lines = [line for f in registration_order(args.files) for line in add_file(s, f, serial=args.serial, sensor_type=args.sensor_type,
                                                              run=args.run, operator=args.operator)]
    print("\n".join(lines))
    return 0


def _count(n: int, noun: str) -> str:
    """``1 run``, ``2 runs``: ``n`` and the noun, plural unless one."""
    return f"{n} {noun}{'' if n == 1 else 's'}"


def _list(archive, args: argparse.Namespace) -> int:  # noqa: ANN001
    from .models import Calibration, Certificate, Run, Sensor

    with archive.session() as s:
        print(f"archive {archive.url}")
        for x in s.query(Sensor).order_by(Sensor.type, Sensor.serial):
            print(f"sensor {x.type} {x.serial} ({x.vendor or '?'} {x.model or '?'}): {_count(len(x.runs), 'run')}, {_count(len(x.calibrations), 'calibration')}")
        for r in s.query(Run).order_by(Run.id):
            who = f"sensor {r.sensor.serial}" if r.sensor else "no sensor"
            verdict = next((f", verdict {v.outcome}" for v in r.verdicts if v.name == "run"), "")
            copies = "".join(f"; copy {c.path}" for c in r.copies)  # the same log (SHA-256) under other paths: one run
            print(f"run #{r.id} {r.started_at:%Y-%m-%d %H:%M:%S} {r.status}{verdict} {r.points} points, {r.procedure} on {r.stand}, "
                  f"{who}: {r.log_path}{copies}" if r.started_at else f"run #{r.id} {r.status}: {r.log_path}{copies}")
        for c in s.query(Calibration).order_by(Calibration.id):
            print(f"calibration #{c.id} {c.calibrated_at:%Y-%m-%d %H:%M:%S} {c.format} of {c.sensor.serial}, "
                  f"{len(c.results)} quantities: {c.source}")
        for c in s.query(Certificate).order_by(Certificate.id):
            print(f"certificate #{c.id} {c.media_type} of run #{c.run_id}: {c.path}")
    return 0


def _verify(archive, args: argparse.Namespace) -> int:  # noqa: ANN001
    from .verify import verify

    with archive.session() as s:
        report = verify(s)
    for line in report.problems:
        print(line)
    print(f"{report.checked} files checked: {report.ok} unchanged, {len(report.problems)} changed or vanished"
          + (f", {report.running} still being written" if report.running else ""))
    return EXIT_SUSPECT if report.problems else 0


def _serve(archive, args: argparse.Namespace) -> int:  # noqa: ANN001
    from .web import serve

    serve(archive, args.port)
    return 0


def _history_configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("serial", metavar="SERIAL", help="the sensor's serial number")
    _db(p)
    p.add_argument("--type", dest="sensor_type", help="the sensor's device kind, when its serial names several")
    p.add_argument("--plot", metavar="DIR", help="write one trend plot per parameter here (PNG)")


def _history_run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from .db import open_archive
    from .history import K_FLAG, find_sensor, history, plot_all

    archive = open_archive(args.db, create=False)
    try:
        with archive.session() as s:
            h = history(s, find_sensor(s, args.serial, args.sensor_type))
    finally:
        archive.close()
    print(f"{h.sensor.type} {h.sensor.serial}: {_count(len(h.calibrations), 'calibration')} "
          + ", ".join(f"#{c.id} {c.calibrated_at:%Y-%m-%d %H:%M}" + " SUSPECT" * bool(c.suspect) for c in h.calibrations))
    for c in h.calibrations:
        if c.suspect:
            print(f"SUSPECT calibration #{c.id}: {c.suspect}")
    for a, b in h.stand_changes():
        print(f"NOTE calibration #{b} is from stand {h.stands[b]}, #{a} from stand {h.stands[a]}: the changes between "
              "them include the stands' differences (turntable, star simulator), not only the sensor's")
    for parameter, entries in sorted(h.parameters.items(), key=lambda item: item[1][-1].of_stand):
        last = entries[-1]
        change = f"change {last.z:+.2f} σ" if last.z is not None else "first"
        sources = {e.u_source for e in entries}
        print(f"  {parameter} [{last.unit}]: {last.value:.9g} ± {last.u:.3g} (u from {'/'.join(sorted(sources))}), {change}"
              if last.u is not None else f"  {parameter} [{last.unit}]: {last.value:.9g}, {change}")
    stand = sorted(p for p, entries in h.parameters.items() if entries[-1].of_stand)
    if stand:
        print(f"{', '.join(stand)}: the stand's quantities, not the sensor's (a star sensor's α, β: its star simulator's "
              "direction): never flagged")
    for parameter, e in h.stand_moves():
        print(f"STAND {parameter}: calibration #{e.calibration} changed by {e.delta:+.4g} {e.unit} = {e.z:+.2f} σ since the previous "
              "one: the stand changed (re-aligned, or another stand), not the sensor")
    flags = h.flags()
    for parameter, e in flags:
        print(f"FLAG {parameter}: calibration #{e.calibration} changed by {e.delta:+.4g} {e.unit} = {e.z:+.2f} σ since the previous one "
              f"(beyond k = {K_FLAG:g})")
    if h.parameters:
        print("change: in units of the fit σ (Type A) of both calibrations, whatever u a budget gave (docs/archive.md)")
    if args.plot:
        paths = plot_all(h, Path(args.plot))
        print(f"{len(paths)} trend plots in {args.plot}")
    return EXIT_SUSPECT if flags else 0


COMMANDS = [
    Command("archive", "the lab archive of runs, calibrations and certificates (SQLite or PostgreSQL): add, list, verify, serve",
            _archive_configure, _archive_run),
    Command("history", "a sensor's calibrations over time: change since the previous one in units of u, flagged beyond k = 2",
            _history_configure, _history_run),
]
