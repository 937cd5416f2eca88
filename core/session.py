"""One run from files to run log: load, validate, compile, check, build the stand, run (or dry-run, or resume).

This is what ``metrostand run`` does; tests and the benchmark call :func:`run_procedure` directly.

Where a run's files land: the run log at ``out`` (default ``runs/<procedure>-<date>-<time>.mcap``, with
``-2``, ``-3``, ... when that name is taken), created exclusively; the files its steps write (an
analysis' ``json``, a report's ``path``, report folders) under relative paths in the folder beside it
named for it, ``<log folder>/<log stem>/``, so that parallel runs never write over each other.
A resume in place (``resume`` and ``out`` the same file, or ``out`` not given) writes a copy of the
completed part, syncs it and renames it over the original in one step before it moves anything.
"""
from __future__ import annotations

import json
import os
import platform
import random
import sys
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator

from .clock import Clock
from .errors import UserError
from .plan import LimitViolation, Plan, make_plan
from .procedure import Procedure, compile_procedure, load_procedure
from .registry import PluginError
from .runlog import RunLog, RunLogReader, copy_header
from .runner import Runner, RunResult
from .stand import StandSpec, build_stand, check_safety_rates, declared_limits, effective_limits, load_stand
from .status import DeviceError


@dataclass
class Prepared:
    procedure: Procedure
    stand: StandSpec
    params: dict[str, Any]
    messages: list
    commands: dict[str, Any] = field(default_factory=dict)  # the plugins' message commands
    base_dir: Path = Path(".")  # where the procedure's relative file references resolve (recorded for replay)


def prepare(procedure: str | Path, stand: str | Path, registry: Any, sets: list[str] | dict[str, Any] | None = None,
            base_dir: str | Path | None = None) -> Prepared:
    """Load and validate both files, resolve parameters and compile (raises ``ValidationFailed``); ``base_dir``:
    where the procedure's relative file references resolve (default: its folder)."""
    proc = load_procedure(procedure, registry, base_dir=base_dir)
    spec = load_stand(stand, registry)
    params = proc.resolve(sets, spec)
    messages = list(compile_procedure(proc, spec, params, registry))
    return Prepared(proc, spec, params, messages, registry.all("message_commands"),
                    Path(base_dir).resolve() if base_dir else proc.path.resolve().parent)


def check(prep: Prepared, stand: Any = None) -> Plan:
    """The plan of ``prep``, with limits from the built ``stand`` if given, else from the stand file alone (the stages'
    declared ``limits`` narrowed by the safety block; a declared rate or acceleration above it is refused)."""
    spec = prep.stand
    if stand is not None:
        limits = {n: stand.limits(n) for n in stand.of("stage")}
        return make_plan(prep.messages, limits, stages=stand.of("stage"), sensors=stand.of("sensor"), marks=prep.procedure.marks,
                         commands=prep.commands)
    own = {n: declared_limits(spec, n) for n in spec.names_of("stage")}
    check_safety_rates(spec, own)
    limits = {n: effective_limits(own[n], spec.safety_limits(n)) for n in own}
    return make_plan(prep.messages, limits, marks=prep.procedure.marks, commands=prep.commands,
                     axes_unknown={n for n in own if not own[n]})


def versions(registry: Any) -> dict[str, str]:
    import mcap
    import numpy

    from . import __version__

    out = {"metrostand": __version__, "python": platform.python_version(), "numpy": numpy.__version__,
           "mcap": getattr(mcap, "__version__", "?")}
    for p in registry.plugins:
        out[f"plugin:{p.name}"] = f"{p.distribution} {p.version}"
    return out


def default_out(prep: Prepared) -> Path:
    """``runs/<procedure>-<date>-<time>.mcap`` (the run log makes it unique, see :func:`.runlog.create_exclusive`)."""
    return Path("runs") / f"{Path(prep.procedure.path).stem}-{time.strftime('%Y%m%d-%H%M%S')}.mcap"


def results_dir(log_path: Path) -> Path:
    """The folder of a run's result files: beside its log, named for it (``runs/a.mcap`` → ``runs/a/``)."""
    return log_path.parent / log_path.stem


def run_procedure(procedure: str | Path, stand: str | Path, *, registry: Any = None, out: str | Path | None = None,
                  sets: list[str] | dict[str, Any] | None = None, seed: int | None = None, dry_run: bool = False,
                  resume: str | Path | None = None, live: Any = None, progress: Callable[[int, int], None] | None = None,
                  factories: dict[str, Any] | None = None, echo: Callable[[str], None] = print,
                  on_message: Callable[[Any], None] | None = None,
                  ask: Callable[[str], str] | None = None, clock: Clock | None = None, serial: str | None = None,
                  base_dir: str | Path | None = None, on_log: Callable[[Path], None] | None = None,
                  warn: Callable[[str], None] | None = None) -> tuple[RunResult | Plan, Path | None]:
    """Run (or dry-run, or resume) a procedure on a stand; returns (result or plan, run-log path).

    Out-of-limit targets raise :class:`LimitViolation` before any device is sent anything. With
    ``resume`` the recorded seed and parameters are used (a ``seed`` or ``sets`` that differ from them
    are refused) and the recorded points are carried over; without ``out``, or with ``out`` the same
    file, the resumed run continues ``resume`` itself. ``out`` must not exist otherwise (a UserError).
    ``clock`` replaces the stand's own (a replay runs hardware recordings on a simulated clock). ``serial``
    names the unit under test (default: its device's identity, :func:`unit_under_test`); ``base_dir`` as in
    :func:`prepare`.
    ``on_log(path)`` is called once the run log holds its header, before anything moves; ``warn(text)`` gets what
    the run goes on despite (a device ``metrostand replay`` could not rebuild, :func:`replay_gaps`).
    """
    from .registry import default_registry

    registry = registry or default_registry()
    reader = None
    if resume is not None:
        reader = RunLogReader(resume)
        info = reader.require_run()
        for name, given in (("procedure", procedure), ("stand", stand)):
            if reader.attachments[name].decode() != Path(given).read_text(encoding="utf-8"):
                raise UserError(f"differs from the {name} file recorded in {resume}", file=given,
                                hint=f"resume with the {name} file the run was started with")
        _check_resume_overrides(procedure, registry, info, sets, seed, Path(resume))
        seed, sets = info["seed"], info["parameters"]
    seed = int(seed if seed is not None else random.SystemRandom().randrange(2**31))
    prep = prepare(procedure, stand, registry, sets, base_dir)
    if dry_run:
        built = build_stand(prep.stand, seed, factories=factories) if prep.stand.simulated or factories else None
        try:
            plan = check(prep, built)
        finally:
            if built is not None:
                built.close()
        echo(plan.describe())
        if plan.violations:
            raise LimitViolation(plan.violations)
        return plan, None

    for text in replay_gaps(prep.stand, registry) if warn is not None else ():
        warn(text)
    in_place = reader is not None and (out is None or Path(out).resolve() == Path(resume).resolve())
    target = Path(resume) if in_place else Path(out) if out is not None else default_out(prep)
    if not target.suffix and not target.exists():  # (an existing path is refused below) the results folder is named for the log without its suffix: the log's own path
        raise UserError("a run log needs a suffix: its result files go into the folder named for it without one",
                        file=target, hint=f"give --out {target.name}.mcap (nothing has run)")
    if results_dir(target).is_file():  # checked now: its files are written only after the run's motion
        raise UserError("is a file, but the run's result files go into the folder of that name", file=results_dir(target),
                        hint="move it away or give another --out (nothing has run)")
    done_points = None
    if reader is not None:
        total = sum(1 for m in prep.messages if m.command == "point_begin")
        done_points = reader.points()  # decoded once, before the stand is built
        done = len(done_points)
        if done >= total:
            raise UserError(f"holds all {total} points of its run already: nothing to resume", file=resume,
                            hint="calibrate or export it as it is")
        echo(f"resuming after point {done} of {total}" + ("" if in_place else f", into {target}"))
    if not in_place and out is not None and target.exists():
        raise UserError("exists already, and a run log is never overwritten", file=target,
                        hint="give another --out" + (f", or leave --out out to continue {resume} itself" if reader else ""))
    log: RunLog | None = None
    runner_ref: list[Runner] = []
    with _starting(stand):
        stand_obj = build_stand(prep.stand, seed, factories=factories, clock=clock,
                                record_bytes=lambda d, direction, b: runner_ref[0].record_bytes(d, direction, b) if runner_ref else None,
                                record_event=lambda d, k, f: runner_ref[0].record_event(d, k, f) if runner_ref else None,
                                record_peer=lambda d, by, op, f: runner_ref[0].record_peer(d, by, op, f) if runner_ref else None)
    try:
        plan = check(prep, stand_obj)
        if plan.violations:
            raise LimitViolation(plan.violations)
        with _starting(stand):  # a resumed log keeps its recorded identities: the devices are not asked again
            devices = device_info(stand_obj) if reader is None else {}
        unit = unit_under_test(prep.stand, devices or (reader.metadata.get("devices", {}) if reader else {}), serial)
        Runner(stand_obj, registry, prep.params, unit=unit, base_dir=prep.base_dir).check_analyses(prep.messages)
        # hardware time is expensive: a run on the wall clock syncs every point to disk (≈ ms against a
        # settle of seconds); a simulated stand only flushes (SIGKILL-safe), at 1.5 ms a point
        # a resume in place writes a hidden copy first (left behind if killed before the switch; the next resume removes it)
        if in_place:
            _remove_dead_copies(target)
        first = target.with_name(f".{target.name}.resuming-{os.getpid()}") if in_place else target
        log = RunLog(first, epoch_ns=reader.run_info()["epoch_ns"] if reader else None,
                     durable=not prep.stand.simulated, unique=in_place or out is None)
        _write_header(log, prep, seed, registry, reader, devices, unit)
        if in_place:
            log.replace(target)
        if on_log is not None:
            on_log(log.path)
        runner = Runner(stand_obj, registry, prep.params, log=log, out_dir=results_dir(log.path), live=live,
                        progress=progress, on_message=on_message, ask=ask, limits=prep.procedure.limits, unit=unit,
                        procedure=prep.procedure.name, base_dir=prep.base_dir)
        runner_ref.append(runner)
        result = runner.run(prep.messages, resume_points=done_points)
    finally:
        if log is not None and not log.closed:
            log.close()
        stand_obj.close()
    return result, log.path


def replay_gaps(spec: StandSpec, registry: Any) -> list[str]:
    """One line per device of ``spec`` that ``metrostand replay`` could not rebuild from the run's log: neither its
    plugin nor any other provides a replay device for its kind or role (the run itself is not affected)."""
    out = []
    for name, dev in spec.devices.items():
        try:
            registry.replay_factory(f"{dev['kind']}/{dev['plugin']}", spec.role(name))
        except PluginError as exc:
            out.append(f"device {name!r}: {exc} — the run goes on, but `metrostand replay` will refuse its run log")
    return out


def _remove_dead_copies(target: Path) -> None:
    """Remove the hidden copies ``.NAME.resuming-PID`` that resumes of ``target`` killed before their switch left
    (those whose process is gone; the original was never touched by them)."""
    for copy in target.parent.glob(f".{target.name}.resuming-*"):
        pid = copy.name.rpartition("-")[2]
        try:
            os.kill(int(pid), 0)
        except ProcessLookupError:
            copy.unlink(missing_ok=True)
        except (ValueError, PermissionError):  # not ours, or a live process of another user
            continue


def _check_resume_overrides(procedure: str | Path, registry: Any, info: dict[str, Any],
                            sets: list[str] | dict[str, Any] | None, seed: int | None, resume: Path) -> None:
    """Refuse a ``--seed`` or ``--set`` that differs from what ``resume`` recorded (either would change
    the points still to run against the completed ones); equal values are accepted."""
    if seed is not None and int(seed) != info["seed"]:
        raise UserError(f"--seed {seed} differs from the seed {info['seed']} the run recorded", file=resume,
                        hint="leave --seed out: a resumed run keeps its recorded seed")
    if not sets:
        return
    names = list(sets) if isinstance(sets, dict) else [s.partition("=")[0].strip() for s in sets]
    given = load_procedure(procedure, registry).resolve(sets)
    recorded = info["parameters"]
    for name in names:
        if json.loads(json.dumps(given[name])) != recorded.get(name):
            raise UserError(f"--set {name}={given[name]!r} differs from the value {recorded.get(name)!r} the run recorded",
                            file=resume, hint="leave --set out: a resumed run keeps its recorded parameters")


class StandNotStarted(UserError):
    """A device failed while the stand was built or identified, before any run log existed; ``device`` names it."""

    def __init__(self, exc: BaseException, stand_file: str | Path):
        self.device = getattr(exc, "device", None)
        super().__init__(f"cannot start the stand: {exc}", file=stand_file,
                         hint="nothing moved and no run log was written; check that each device is powered and reachable "
                              "at its address in the stand file (or start its emulator: metrostand emulate)")


@contextmanager
def _starting(stand_file: str | Path) -> Iterator[None]:
    """Device errors while the stand is built and identified as a :class:`StandNotStarted`."""
    try:
        yield
    except (DeviceError, ConnectionError, TimeoutError) as exc:
        raise StandNotStarted(exc, stand_file) from None


def device_info(stand: Any) -> dict[str, str]:
    """Per device: identity and, for stages, the device's own limits (JSON strings, the ``devices`` metadata)."""
    out = {}
    for name, dev in stand.devices.items():
        ident = dev.identify()
        limits = {a: vars(lim) for a, lim in getattr(dev, "limits", {}).items()}
        out[name] = json.dumps({"identity": ident.as_dict(), "limits": limits})
    return out


def unit_under_test(spec: StandSpec, devices: dict[str, str], serial: str | None) -> dict[str, Any]:
    """The unit under test of a run: ``serial`` (``--serial``) or the serial its device reports (the stand's
    ``unit_under_test``, else its only device that is neither stage nor light); ``devices``: the ``devices``
    metadata. A ``serial`` that differs from the one the device reports is refused (the wrong unit on the stand?)."""
    name = spec.unit_device()
    identity = json.loads(devices[name]).get("identity", {}) if name in devices else {}
    reported = identity.get("serial", "")
    if serial and reported and serial != reported:
        raise UserError(f"--serial {serial} differs from the serial {reported} that device {name!r} reports", file=spec.path,
                        hint="nothing moved: check which unit is on the stand, or leave --serial out")
    source = "--serial" if serial else f"identity of device {name}" if reported else ""
    return {"serial": serial or reported, "source": source, "device": name, "identity": identity}


def _operator() -> str:
    """Who runs it: the login name (``$METROSTAND_OPERATOR`` overrides)."""
    import getpass

    try:
        return os.environ.get("METROSTAND_OPERATOR") or getpass.getuser()
    except (KeyError, OSError):
        return ""


def _write_header(log: RunLog, prep: Prepared, seed: int, registry: Any, reader: RunLogReader | None,
                  devices: dict[str, str], unit: dict[str, Any]) -> None:
    """The run log's header: the ``run`` metadata (with the unit under test, known before the verdict names it),
    the devices' identities and limits, the procedure (a resumed run: the recorded header and points)."""
    if reader is not None:
        copy_header(reader, log)
        for topic, t_ns, data in reader.prefix_through_last_point():
            log.write_raw(topic, data, t_ns)
        log.metadata("resume", {"from": json.dumps(str(reader.path)), "points": json.dumps(reader.point_count())})
        return
    log.metadata("run", {"seed": json.dumps(seed), "parameters": json.dumps(prep.params),
                         "procedure_name": json.dumps(prep.procedure.name), "stand_name": json.dumps(prep.stand.name),
                         "epoch_ns": json.dumps(log.epoch_ns), "versions": json.dumps(versions(registry)),
                         "argv": json.dumps(sys.argv), "procedure_dir": json.dumps(str(prep.base_dir)),
                         "operator": json.dumps(_operator()), "unit_under_test": json.dumps(unit)})
    log.metadata("devices", devices)
    log.attach("procedure", prep.procedure.text.encode())
    log.attach("stand", prep.stand.text.encode())
    log.flush()
