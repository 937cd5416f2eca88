"""Hook specifications of metrostand plugins (pluggy, project name ``metrostand``).

A plugin is a module named by an entry point of the group ``metrostand``; it implements any of the
hooks below with ``@hookimpl``. Built-in plugins register through the same entry points as a
vendor's package. Each hook returns a list of descriptors; the registry (``metrostand.registry``)
collects them and reports clashes and import failures by entry-point name.

Plugin modules must import quickly: keep scipy, cv2, rerun and matplotlib imports inside functions.
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator

import pluggy

from .clock import Clock

PROJECT = "metrostand"
hookspec = pluggy.HookspecMarker(PROJECT)
hookimpl = pluggy.HookimplMarker(PROJECT)


@dataclass
class DeviceContext:
    """What a device factory gets besides its own settings.

    ``record_bytes(direction, data)`` stores raw transport bytes in the run log (direction ``"tx"``
    or ``"rx"``); ``record_event(kind, fields)`` stores driver events (retries, reconnects, faults);
    ``peer(name)`` returns another device of the same stand (a sensor looks at the stage it is
    mounted on) through a :class:`metrostand.peers.PeerView`, which logs the stage reads made through
    it as this device's (replayed in their place); ``base_dir`` is the stand file's folder; ``connection`` the
    device's ``connection:`` block of the stand file (transport settings of hardware drivers).
    """

    name: str
    clock: Clock
    stand: dict[str, Any]
    base_dir: Path
    record_bytes: Callable[[str, bytes], None] = lambda direction, data: None
    record_event: Callable[[str, dict[str, Any]], None] = lambda kind, fields: None
    peer: Callable[[str], Any] = lambda name: None
    seed: int | None = None
    connection: dict[str, Any] | None = None
    on_close: list[Callable[[], None]] = field(default_factory=list)


@dataclass
class DeviceKind:
    """A device type a stand file can name: ``{kind: turntable, plugin: <name>, ...settings}``.

    ``role`` is what procedure steps use the device as: ``stage``, ``light``, ``sensor`` (the built-in
    steps' roles) or a plugin's own; empty: ``stage`` for a ``turntable``, ``light`` for a ``light_source``
    (:data:`DEFAULT_ROLES`), else the ``kind`` itself. ``limits(settings)``: a stage's own axis
    limits (``metrostand.devices.AxisLimits`` by axis) from its settings, as its factory sets them, for
    the checks made before it is built (``validate``, the dry run of a hardware stand); ``None``: the
    settings' ``limits`` block.
    """

    kind: str  # the device class the stand file names: turntable, light_source, imu, ...
    name: str
    factory: Callable[[dict[str, Any], DeviceContext], Any]
    settings_schema: dict[str, Any] = field(default_factory=lambda: {"type": "object"})
    description: str = ""
    simulated: bool = False  # True: runs on the simulated clock
    role: str = ""
    limits: Callable[[dict[str, Any]], dict[str, Any]] | None = None

    @property
    def device_role(self) -> str:
        return self.role or DEFAULT_ROLES.get(self.kind, self.kind)


DEFAULT_ROLES = {"turntable": "stage", "light_source": "light"}
"""The role of a device kind whose :class:`DeviceKind` declares none (every turntable is a stage)."""


@dataclass(frozen=True)
class Measurement:
    """What an analysis or a step measures: ``name`` (unique within what a procedure runs), ``unit`` (as written
    in limits: ``arcsec``, ``deg/h``, ``1`` for a ratio), ``shape`` (the dimensions of its value, ``()``: a
    scalar; e.g. ``("channel",)``: a mapping label -> value), ``description``; ``uncertainty``: its producer
    reports each value's standard uncertainty u (same unit) and coverage factor k (an analysis in its result's
    ``uncertainties`` {name: {"u": like the value, "k": k}}, a step's handler through ``Runner.measure``), so that a
    limit may narrow by U = k u (``guard_band: U``). A procedure may put limits on it (core/limits.py)."""

    name: str
    unit: str
    shape: tuple[str, ...] = ()
    description: str = ""
    uncertainty: bool = False


@dataclass
class StepType:
    """A procedure step type: ``compile(step, ctx)`` yields plain engine messages.

    ``measurements``: what its messages' handlers measure (reported with ``Runner.measure``). ``check(body,
    registry)``: checks of a schema-valid body that need no stand (names of other plugins' parts), run when the
    procedure loads (``validate`` without ``--stand`` too): ``(path within the body, problem)`` each."""

    name: str
    schema: dict[str, Any]
    compile: Callable[[dict[str, Any], Any], Iterator[Any]]
    description: str = ""
    measurements: tuple[Measurement, ...] = ()
    check: Callable[[dict[str, Any], Any], list[tuple[tuple, str]]] | None = None


@dataclass
class NominalSection:
    """The nominal values an analysis reads from the stand file's ``nominal: {<key>: ...}`` section, with the
    JSON schema they are validated against when the stand loads. ``legacy_key``: a top-level stand key the
    section was written under before (accepted with a deprecation warning). ``suspect(section)``: values that are
    valid but implausible (a unit slip), ``(path within the section, what and its likely cause)`` each: ``metrostand
    validate`` reports them as SUSPECT (exit 3)."""

    key: str
    schema: dict[str, Any]
    legacy_key: str = ""
    suspect: Callable[[dict[str, Any]], list[tuple[tuple, str]]] | None = None


@dataclass
class Analysis:
    """An analysis a procedure or the CLI can run on a data set (calibrator, diagnoser, ...).

    ``nominal``: the stand's nominal section it reads (``AnalysisContext.nominal`` holds it);
    ``measurements``: what it measures; ``measure(result)`` their values from its result, {name: value}
    (default: the result's ``measurements`` mapping); a value ``None`` means not applicable (skipped);
    ``check(ctx)``: what it can refuse before anything moves (the stand built, the unit under test known, no point
    yet: ``ctx.unit``, ``ctx.args``), a UserError (exit 2) that stops the run before its log is written.
    ``checked(result, source)``: what the analysis' own checks of its ``result`` found, ``(passed, line)`` (None: the
    result carries no checks); ``source`` names the run log, for the line's what-to-do. ``metrostand run`` prints
    the line at the end and exits 3 when a check failed (a suspect result) and the verdict is PASS.
    ``args_schema``: the JSON schema of a procedure analysis step's ``args``, checked when the procedure loads (a
    value written as an expression ``${...}`` passes) and again, evaluated, when it compiles: before the run."""

    name: str
    kind: str  # "calibrator" | "diagnoser" | "acceptance" | ...
    run: Callable[..., dict[str, Any]]
    description: str = ""
    summarize: Callable[[dict[str, Any]], list[str]] | None = None  # human-readable lines of a result
    nominal: NominalSection | None = None
    measurements: tuple[Measurement, ...] = ()
    measure: Callable[[dict[str, Any]], dict[str, Any]] | None = None
    check: Callable[[Any], None] | None = None
    checked: Callable[[dict[str, Any], str], tuple[bool, str] | None] | None = None
    args_schema: dict[str, Any] = field(default_factory=lambda: {"type": "object"})

    def values(self, result: dict[str, Any]) -> dict[str, Any]:
        """The values of its measurements in ``result``."""
        return dict(self.measure(result) if self.measure is not None else result.get("measurements") or {})

    def uncertainties(self, result: dict[str, Any]) -> dict[str, Any]:
        """The uncertainties its result reports, {name: {"u": like the value, "k": coverage factor}}."""
        return dict(result.get("uncertainties") or {})


@dataclass
class MessageCommand:
    """A message command a plugin's step types may emit, with its handler (like bluesky's ``register_command``).

    ``run(runner, msg)`` executes it (``runner``: :class:`metrostand.runner.Runner`: its ``devices``,
    ``clock``, ``log``, ``event()``, ``current`` point); ``plan(msg, check) -> seconds`` estimates its
    duration before anything moves (dry run and every run) and may refuse it with ``check.refuse(msg,
    text)`` (``check``: :class:`metrostand.plan.PlanCheck`); ``teardown(runner)`` runs at the end of every
    run that executed the command, whatever happened (stop what it started); ``on_resume``: ``skip`` a
    message outside points before the resume point (done already), or ``run`` it again (it sets state the
    rest depends on: a mode, a tag).
    """

    name: str
    run: Callable[[Any, Any], None]
    plan: Callable[[Any, Any], float] | None = None
    teardown: Callable[[Any], None] | None = None
    on_resume: str = "skip"
    description: str = ""


@dataclass
class ReplayFactory:
    """How ``metrostand replay`` builds a device from its recorded exchanges: ``make(settings, ctx, tape)``,
    for devices of kind ``<kind>/<plugin>`` (``device_kind``) or for every device of ``role`` that has none."""

    make: Callable[[dict[str, Any], DeviceContext, Any], Any]
    device_kind: str = ""
    role: str = ""
    description: str = ""

    @property
    def key(self) -> str:
        return self.device_kind or f"role:{self.role}"


@dataclass
class ModelExtension:
    """An effect of an analysis model's catalogue (an effect it can simulate and fit), by id."""

    id: str
    factory: Callable[..., Any]
    description: str = ""


@dataclass
class Command:
    """A ``metrostand`` sub-command: ``configure(parser)`` adds its arguments, ``run(args)`` returns the exit code."""

    name: str
    help: str
    configure: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]


@dataclass
class RunOption:
    """An option a plugin adds to ``metrostand run`` (``--<name> VALUE``): ``open(value)`` before the stand is
    built (a bad value is a UserError, nothing moved) returns the option's state for the run (an open archive, ...),
    which ``started(state, log_path)`` gets once the run log holds its header, ``finished(state, log_path)`` when
    the run ended, however it ended (the log says how), and ``close(state)`` when the command ends."""

    name: str
    help: str
    metavar: str
    open: Callable[[str], Any]
    started: Callable[[Any, Path], None]
    finished: Callable[[Any, Path], None]
    close: Callable[[Any], None]


@dataclass
class Emulator:
    """A device emulator ``metrostand emulate NAME [--listen ADDR]`` can run in the foreground. ``settings_schema``:
    the JSON schema ``--settings FILE`` is checked against (located errors) before ``serve`` gets the settings."""

    name: str
    help: str
    serve: Callable[[str | None, dict[str, Any]], None]
    default_listen: str | None = None
    settings_schema: dict[str, Any] = field(default_factory=lambda: {"type": "object"})


@dataclass
class DataHandler:
    """Runs a generic command (``calibrate``, ``diagnose``) on data of one format (the ``format:`` line of a
    data set's descriptor): ``run(args)`` returns the exit code. Lets each sensor type's plugin answer
    ``metrostand calibrate DATA`` for its own data without a flag and without core knowing the formats.

    ``args`` holds the command's own arguments (paths as given): ``calibrate``: ``data`` (the descriptor or run
    log), ``json`` (the document to write), ``report`` (a folder, or None), ``effect``, ``fixed``, ``loss``;
    ``diagnose``: ``data``, ``json``, ``report``, ``alpha``; ``export``: ``run`` (the run log), ``directory`` (the
    data set folder to write). A handler of a run log reads it itself (:class:`metrostand.runlog.RunLogReader`)."""

    command: str
    format: str
    run: Callable[[argparse.Namespace], int]


@dataclass
class UncertaintyModel:
    """The uncertainty budget of one data format (docs/uncertainty.md): ``load(path, warn)`` returns an object
    implementing ``metrostand.plugins.uncertainty.budget.BudgetProblem`` for the data at ``path`` (a data set
    descriptor of that format, or a run log); ``quantities`` names the Type B quantities it can propagate.
    ``takes_reader``: ``load`` also takes ``reader=``, a run log at ``path`` as the command read it already (its
    :class:`metrostand.runlog.RunLogReader`, run header checked), not to parse the log again; else it reads it.
    ``measurand_keys(budget)``: the keys of every measurand a budget document of this format must have, from what it
    records of the calibration (``metrostand certificate`` refuses one without them); None: not checked."""

    format: str
    load: Callable[..., Any]
    quantities: tuple[str, ...] = ()
    description: str = ""
    takes_reader: bool = False
    measurand_keys: Callable[[dict[str, Any]], list[str]] | None = None


@dataclass
class LiveRenderer:
    """Plugin entities of the live view: ``make()`` returns an object with optional ``point(view, record)`` and
    ``analysis(view, name, result, points)`` methods (``view``: :class:`metrostand.liveview.LiveView`, whose ``rec``
    is the rerun recording stream and ``rr`` the rerun module)."""

    name: str
    make: Callable[[], Any]
    description: str = ""


class Specs:
    @hookspec
    def metrostand_device_kinds(self) -> list[DeviceKind]:
        """Device types this plugin can build."""

    @hookspec
    def metrostand_step_types(self) -> list[StepType]:
        """Procedure step types."""

    @hookspec
    def metrostand_analyses(self) -> list[Analysis]:
        """Analyses (calibrators, diagnosers)."""

    @hookspec
    def metrostand_model_extensions(self) -> list[ModelExtension]:
        """Effects an analysis' model can simulate and fit."""

    @hookspec
    def metrostand_commands(self) -> list[Command]:
        """Command-line sub-commands."""

    @hookspec
    def metrostand_run_options(self) -> list[RunOption]:
        """Options of ``metrostand run`` (registering the run somewhere as it runs, ...)."""

    @hookspec
    def metrostand_emulators(self) -> list[Emulator]:
        """Device emulators."""

    @hookspec
    def metrostand_data_handlers(self) -> list[DataHandler]:
        """Generic commands for this plugin's data formats."""

    @hookspec
    def metrostand_live_renderers(self) -> list[LiveRenderer]:
        """Plugin entities of the live view."""

    @hookspec
    def metrostand_message_commands(self) -> list[MessageCommand]:
        """Message commands (with their handlers) this plugin's step types emit."""

    @hookspec
    def metrostand_replay_factories(self) -> list[ReplayFactory]:
        """Replay devices for device kinds or roles."""

    @hookspec
    def metrostand_uncertainty_models(self) -> list[UncertaintyModel]:
        """Uncertainty budgets of data formats (``metrostand budget``)."""
