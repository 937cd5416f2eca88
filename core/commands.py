"""Core's ``metrostand`` sub-commands: validate, run, replay, recover (heavy imports inside ``run`` functions).

Exit codes (see :mod:`metrostand.errors`): 0 success, 2 bad input or a target outside the soft limits
(nothing moved), 3 aborted by the operator, 4 device fault (also a completed run whose teardown failed),
5 replay divergence (commands, analysis results or verdicts), 6 a run whose verdict is FAIL, 7 a run whose
verdict is ERROR; errors reach the user through the CLI's one error path (core/cli.py).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from .errors import EXIT_ERROR, EXIT_FAIL, EXIT_SUSPECT, EXIT_USER, UserError, as_user_error
from .hooks import Command
from .options import integer, output_file
from .output import say


def _err(text: str) -> None:
    print(text, file=sys.stderr)


# -- validate ------------------------------------------------------------------------------------

def _validate_configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("files", nargs="+", metavar="FILE", help="stand, procedure or data sheet YAML file(s)")
    p.add_argument("--stand", help="for a procedure: also compile it against this stand (devices, nominal values, limits)")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="NAME=VALUE", help="parameter override")


def _validate_run(args: argparse.Namespace) -> int:
    from .plan import LimitViolation
    from .procedure import load_procedure
    from .registry import default_registry
    from .session import check, prepare
    from .stand import load_stand, suspect_values
    from .validation import detect_kind, load_yaml

    reg = default_registry()
    bad = suspect = 0
    for file in args.files:  # every file is checked: its problems are reported and the next one follows
        try:
            data, _, _ = load_yaml(file)
            kind = detect_kind(data)
            if kind == "unknown" and isinstance(data, dict) and "limits" in data:
                from .limits import load_datasheet

                limits, _ = load_datasheet(Path(file))
                print(f"{file}: ok, data sheet {data.get('name')!r} with {len(limits)} limits")
            elif kind == "stand":
                spec = load_stand(file, reg)
                odd = suspect_values(spec, reg)
                for issue in odd:
                    _err(f"metrostand validate: {issue} — check the value and its unit")
                suspect += bool(odd)
                print(f"{file}: {'SUSPECT' if odd else 'ok'}, stand {spec.name!r} with {len(spec.devices)} devices")
            elif kind == "procedure" and args.stand:
                prep = prepare(file, args.stand, reg, args.sets)
                plan = check(prep)
                if plan.violations:
                    raise LimitViolation(plan.violations)
                print(f"{file}: ok, procedure {prep.procedure.name!r}: {len(prep.messages)} messages, {plan.points} points")
            elif kind == "procedure":
                proc = load_procedure(file, reg)
                proc.resolve(args.sets)
                print(f"{file}: ok, procedure {proc.name!r} with {len(proc.parameters)} parameters (its devices, compiled "
                      "steps and targets against the stage limits need the stand: --stand STAND)")
            else:
                raise UserError("neither a stand file (with 'devices') nor a procedure file (with 'steps') nor a data sheet "
                                "(with 'limits')", file=file, line=1, col=1, hint="a stand file has 'devices', a procedure "
                                "file 'steps', a data sheet 'limits' (schemas/stand.schema.json, schemas/procedure.schema.json, "
                                "schemas/datasheet.schema.json)")
        except UserError as exc:
            for line in exc.lines():
                _err(f"metrostand validate: {line}")
            bad += 1
    return EXIT_USER if bad else EXIT_SUSPECT if suspect else 0


# -- run -----------------------------------------------------------------------------------------

def _rerun_target(text: str) -> str:
    from .liveview import check_target

    try:
        return check_target(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _run_configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("procedure", metavar="PROCEDURE", help="procedure YAML file")
    p.add_argument("--stand", required=True, help="stand YAML file")
    p.add_argument("--out", type=output_file, help="run log, a new file (default runs/<procedure>-<timestamp>.mcap); result files go into "
                                 "the folder beside it named for it")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="NAME=VALUE", help="parameter override (typed)")
    p.add_argument("--dry-run", action="store_true", help="print the planned moves and duration; reject out-of-limit targets")
    p.add_argument("--rerun", metavar="spawn|serve|save:PATH", type=_rerun_target, help="live view with rerun")
    p.add_argument("--resume", metavar="RUN.mcap", help="continue a run after its last completed point, in RUN.mcap itself "
                                                          "unless --out names a new file (recorded seed and parameters)")
    p.add_argument("--seed", type=integer(0), help="noise seed of simulated devices (default: random, recorded)")
    p.add_argument("--no-progress", action="store_true", help="no progress (bar on a terminal, lines otherwise)")
    p.add_argument("--serial", help="serial number of the unit under test (default: the one its device reports)")
    p.add_argument("--junit", type=output_file, metavar="FILE", help="write the verdict as JUnit XML (one test case per measurement)")
    from .registry import default_registry

    for opt in default_registry().all("run_options").values():  # plugins' options (e.g. --archive URL)
        p.add_argument(f"--{opt.name}", metavar=opt.metavar, help=opt.help, dest=f"run_option_{opt.name}")


def _run_options(args: argparse.Namespace) -> list[tuple]:
    """``(option, state)`` of the plugins' run options given, each opened (its value checked) before anything is built;
    when one's ``open`` fails, those opened before it are closed (:func:`_close_options`) and its error propagates."""
    from .registry import default_registry

    given = [(o, getattr(args, f"run_option_{o.name}", None)) for o in default_registry().all("run_options").values()]
    opened: list[tuple] = []
    try:
        for o, v in given:
            if v is not None:
                opened.append((o, o.open(v)))
    except BaseException as exc:
        _close_options(opened, exc)
        raise
    return opened


def _close_options(options: list[tuple], failure: BaseException | None) -> None:
    """Each run option's ``close(state)``, the last opened first, every one even when one raises. The first error wins:
    ``failure`` (the one propagating already, if any) or else the first ``close``'s, raised here after the rest
    closed; every later one becomes a note of it (which the CLI prints after it)."""
    first: Exception | None = None
    for opt, state in reversed(options):
        try:
            opt.close(state)
        except Exception as exc:
            if failure is None and first is None:
                first = exc
                continue
            err = as_user_error(exc)
            text = (str(exc).strip().splitlines() or [""])[0]
            lines = err.lines() if err is not None else [f"closing --{opt.name}: internal error {type(exc).__name__}: {text}"]
            for line in lines:
                (failure or first).add_note(line)
    if first is not None:
        raise first


def _run_run(args: argparse.Namespace) -> int:
    from .runner import RunAborted
    from .session import run_procedure
    from .status import DeviceError

    live = progress = None
    options = [] if args.dry_run else _run_options(args)
    logs: list[Path] = []

    def on_log(path: Path) -> None:
        logs.append(path)
        for opt, state in options:
            opt.started(state, path)

    completed, failure = False, None
    try:
        if args.rerun:
            from .liveview import LiveView

            live = LiveView(args.rerun)
        if not args.no_progress and not args.dry_run:  # off a terminal: a count line every tenth or 5 s
            from .progress import Progress

            progress = Progress("run", counts=True)
        result, path = run_procedure(args.procedure, args.stand, out=args.out, sets=args.sets, seed=args.seed, dry_run=args.dry_run,
                                     resume=args.resume, live=live, progress=progress, serial=args.serial,
                                     on_log=on_log if options else None, warn=lambda text: _err(f"metrostand run: warning: {text}"))
        completed = True
    except RunAborted as exc:
        _verdict(args, getattr(exc, "verdict", None), None)
        _err(f"aborted: {exc} ({_teardown_line(exc)})")
        return 3
    except DeviceError as exc:
        _verdict(args, getattr(exc, "verdict", None), None)
        _err(f"device fault: {exc} ({_teardown_line(exc)})")
        return 4
    except Exception as exc:  # the CLI reports it, with the options' failures after it (their notes)
        failure = exc
        raise
    finally:
        try:
            if progress is not None:
                progress.close()
            if live is not None:
                live.close()
        finally:  # the run options finish and close even when the viewer fails to close (the archive still registers the run)
            _end_options(options, logs[0] if logs else None, completed, failure)
    if path is None:
        return 0
    _verdict(args, result.verdict, path)
    suspect = _checked(result.analyses, path)
    say(f"run log: {path} ({len(result.points)} points)")
    if result.teardown is not None and not result.teardown.ok:
        _err(result.teardown.line())
        return 4
    return {"fail": EXIT_FAIL, "error": EXIT_ERROR}.get(result.verdict.get("outcome", "pass"), EXIT_SUSPECT if suspect else 0)


def _checked(analyses: dict[str, Any], path: Path) -> bool:
    """Print what each analysis' own checks found in its result (``Analysis.checked``); True when one failed."""
    from .registry import default_registry

    reg, suspect = default_registry(), False
    for name, result in analyses.items():
        fn = reg.analysis(name).checked
        found = fn(result, str(path)) if fn is not None else None
        if found is not None:
            passed, line = found
            say(f"{name}: {line}" if passed else f"metrostand run: {line}")
            suspect = suspect or not passed
    return suspect


def _end_options(options: list, log: Path | None, completed: bool, failure: Exception | None) -> None:
    """The run options' ``finished`` (:func:`_finish_options`, when the run log was begun: ``log``), then their
    ``close`` (:func:`_close_options`), whatever ``finished`` did: the first error propagates."""
    try:
        if log is not None:
            _finish_options(options, log, completed, failure)
    except Exception as exc:
        _close_options(options, exc)
        raise
    _close_options(options, failure)


def _finish_options(options: list, log: Path, completed: bool, failure: Exception | None) -> None:
    """Each run option's ``finished(state, log)``. After a run that ended early an option's failure is one more line
    after the run's own, whose status stands: printed after the abort or device fault line already printed, or a
    note of the run's error ``failure`` (which the CLI prints after it); after a completed run it is the command's error."""
    for opt, state in options:
        try:
            opt.finished(state, log)
        except Exception as exc:
            err = as_user_error(exc)
            if completed or err is None:
                raise
            for line in err.lines():
                if failure is not None:
                    failure.add_note(line)
                else:
                    _err(f"metrostand run: {line}")


def _verdict(args: argparse.Namespace, record: dict | None, path: Path | None) -> None:
    """Print the verdict table (when the run measured anything) and write ``--junit``."""
    if not record:
        return
    from .verdict import table

    if record["measurements"] or record["outcome"] != "pass":
        say(table(record))
    if args.junit:
        from .junit import write_junit

        write_junit(args.junit, record, record.get("procedure", ""), path)


def _teardown_line(exc: BaseException) -> str:
    """What the teardown did, as the runner reported it (an error before the run began had none to do)."""
    report = getattr(exc, "teardown", None)
    return report.line() if report is not None else "before the run began: nothing was moved or switched on"


# -- replay --------------------------------------------------------------------------------------

def _replay_configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("run_log", metavar="RUN.mcap")
    p.add_argument("--procedure", help="an edited procedure to replay instead of the recorded one")
    p.add_argument("--out", type=output_file, help="write the replay's own run log here")


def _replay_run(args: argparse.Namespace) -> int:
    from .replay import replay

    rep = replay(args.run_log, procedure=args.procedure, out=args.out)
    if rep.divergence:
        _err(rep.divergence)
        return 5
    for d in rep.analysis_diffs + rep.verdict_diffs:
        _err(d)
    if rep.analysis_diffs or rep.verdict_diffs:
        return 5
    same = f", same device fault ({rep.fault})" if rep.fault else ""
    same += f", same verdict ({rep.verdict.upper()})" if rep.verdict else ""
    print(f"{args.run_log}: replayed {rep.points} points, same commands, same analysis results{same}")
    return 0


# -- recover -------------------------------------------------------------------------------------

def _recover_configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("run_log", metavar="RUN.mcap")
    p.add_argument("--out", type=output_file, help="the repaired file (default RUN-recovered.mcap)")


def _recover_run(args: argparse.Namespace) -> int:
    from .runlog import recover

    out = args.out or str(Path(args.run_log).with_suffix("")) + "-recovered.mcap"
    reader = recover(args.run_log, out)
    damage = reader.damage()
    state = f"truncated: {damage.what}" if damage is not None else "complete"
    print(f"{args.run_log}: {state}; {len(reader.points())} completed points, {len(reader.messages)} messages -> {out}")
    return 0


CORE_COMMANDS = [
    Command("validate", "check stand and procedure files (errors name file, line, column and field)", _validate_configure, _validate_run),
    Command("run", "run a procedure on a stand (or --dry-run it), writing an MCAP run log", _run_configure, _run_run),
    Command("replay", "re-run a recorded run against its recorded responses; report the first divergence", _replay_configure, _replay_run),
    Command("recover", "rewrite a truncated (killed) run log as a well-formed MCAP", _recover_configure, _recover_run),
]
