"""The runner: executes a compiled message stream on a built stand, logging everything to the run log.

Points (``point_begin`` .. ``point_end``) are the unit of checkpointing: at each ``point_end`` the
point record (with every ``Checkpointable`` device's snapshot and the clock) goes to ``/run/point``
and the log is flushed. ``resume`` skips the messages of completed points, restores the snapshots
of the last one and continues; when that point lies inside a rate segment whose ``rate_start`` came before
it (points during constant-rate motion, such as a sweep's frames), the stage is spun up again first. Ctrl-C asks pause/resume/abort at the next message boundary, or at once
in a wait (abort when stdin is not a terminal); SIGTERM and SIGHUP abort there (:mod:`metrostand.signals`). The teardown always runs: stages stopped (spinning axes of a rate
segment included), light sources off, run log closed.
"""
from __future__ import annotations

import contextlib
import json
import signal
import sys
import threading
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator

from . import signals
from .clock import WallClock
from .devices import Checkpointable, LightSource, RateStage, RotaryStage
from .errors import PluginBug, UserError
from .messages import Msg
from .output import say
from .readings import Channel, conform, encode_capture
from .records import AnalysisContext, PointRecord
from .registry import PluginError, Registry
from .runlog import RunLog
from .stand import plugin_code
from .status import DeviceError
from .verdict import DEFAULT_K, MeasurementVerdict, Verdicts, json_values, planned_steps


TEARDOWN = Msg("teardown", None, {}, "teardown")
"""Where the teardown's records are (no message runs)."""


class RunAborted(RuntimeError):
    """The operator (or a non-interactive Ctrl-C, a SIGTERM or SIGHUP) aborted the run; the teardown has run (``teardown``: its report)."""

    teardown: "TeardownReport | None" = None


@dataclass
class TeardownReport:
    """What the teardown did: each action that succeeded (``done``) and each that failed, with its error."""

    done: list[str] = field(default_factory=list)  # "<stage> stopped", "<light source> off", "run log closed"
    failed: list[str] = field(default_factory=list)  # "<stage> not stopped (<its error>)"

    @property
    def ok(self) -> bool:
        return not self.failed

    def line(self) -> str:
        """One line for the operator; a failure first, since it may leave a stage moving or a light on."""
        done = ", ".join(self.done) or "nothing"
        if self.ok:
            return f"teardown done: {done}"
        return f"teardown FAILED: {'; '.join(self.failed)} — check those devices by hand; done: {done}"


@dataclass
class RunResult:
    points: list[PointRecord]
    analyses: dict[str, dict[str, Any]] = field(default_factory=dict)
    reports: list[str] = field(default_factory=list)
    status: str = "completed"  # completed | aborted | fault
    teardown: TeardownReport | None = None
    verdict: dict[str, Any] = field(default_factory=dict)  # the /verdict/run record (metrostand.verdict)


class NullLog:
    """Stands in for :class:`RunLog` when nothing is recorded."""

    def write(self, topic: str, obj: Any, t_s: float = 0.0) -> None: ...
    def write_bytes(self, topic: str, data: bytes, t_s: float = 0.0) -> None: ...
    def describe_readings(self, topic: str, channels: list) -> None: ...
    def flush(self) -> None: ...
    def close(self) -> None: ...


class Runner:
    """Runs messages on ``stand`` (a :class:`metrostand.stand.Stand`).

    ``live`` is an optional live view (:class:`metrostand.liveview.LiveView`), ``progress`` a callable
    ``(done, total)`` called after each point, ``ask`` the Ctrl-C prompt (returns ``p``/``r``/``a``);
    ``limits`` (measurement name -> :class:`~metrostand.limits.Limit`) judge the measurements, ``unit`` identifies
    the unit under test in the verdict (:mod:`metrostand.verdict`).
    """

    def __init__(self, stand: Any, registry: Any, params: dict[str, Any], *, log: Any = None, out_dir: Path | None = None,
                 live: Any = None, progress: Callable[[int, int], None] | None = None,
                 ask: Callable[[str], str] | None = None, on_message: Callable[[Msg | None], None] | None = None,
                 limits: dict[str, Any] | None = None, unit: dict[str, Any] | None = None, procedure: str = "",
                 base_dir: Path | None = None):
        self.base_dir = base_dir
        self.verdicts = Verdicts(dict(limits or {}), [], dict(unit or {}), procedure)
        self.stand = stand
        self.registry = registry
        self.params = params
        self.log = log or NullLog()
        self.out_dir = Path(out_dir or ".")
        self.live = live
        if live is not None:
            live.bind(registry)
        self.progress = progress
        self.ask = ask
        self.on_message = on_message
        self.clock = stand.clock
        self.devices = stand.devices
        self.stages = {n: d for n, d in self.devices.items() if isinstance(d, RotaryStage)}
        self.lights = {n: d for n, d in self.devices.items() if isinstance(d, LightSource)}
        self.checkpointable = {n: d for n, d in self.devices.items() if isinstance(d, Checkpointable)}
        self._topics: dict[tuple[str, str], str] = {}
        self._channels: dict[str, list[Channel]] = {}
        self._interrupted = threading.Event()  # a stop signal came (``_signal``: which), answered by _on_interrupt
        self._signal: int = signal.SIGINT
        self.result = RunResult([])
        self._cur: PointRecord | None = None
        self._at_rate: dict[str, float] = {}  # stage -> clock time its last rate_start reached the rates
        self._handlers = {"move": self._move, "sleep": self._sleep, "capture": self._capture, "light": self._light,
                          "rate_start": self._rate_start, "rate_hold": self._rate_hold, "rate_stop": self._rate_stop,
                          "point_begin": self._point_begin, "point_end": self._point_end,
                          "checkpoint": self._checkpoint, "analysis": self._analysis, "report": self._report}
        self.commands: dict[str, Any] = dict(registry.all("message_commands")) if registry is not None else {}
        for name, cmd in self.commands.items():
            if name in self._handlers:
                raise PluginError(f"message command {name!r} of a plugin has the name of a core command")
            self._handlers[name] = lambda m, cmd=cmd: self._plugin_command(cmd, m)
        self._ran: dict[str, Any] = {}  # plugin commands executed in this run, for their teardown
        self._msg = TEARDOWN  # the message running (a peer's reads are recorded at it)

    # -- logging helpers -----------------------------------------------------------------------
    def topic(self, prefix: str, device: str, leaf: str) -> str:
        key = (device, leaf)
        t = self._topics.get(key)
        if t is None:
            t = self._topics[key] = f"/{prefix}/{device}/{leaf}"
        return t

    @staticmethod
    def _head(m: Msg, op: str, /, **fields: Any) -> dict[str, Any]:
        """A device record of the run log: ``op``, its fields, and where in the procedure (step path, point)."""
        return {"op": op, **fields, "step_path": m.step_path, "point": m.point}

    def _record(self, prefix: str, device: str, leaf: str, m: Msg, op: str, /, **fields: Any) -> None:
        """Log a device record (:meth:`_head`) on ``/prefix/device/leaf``, now."""
        self.log.write(self.topic(prefix, device, leaf), self._head(m, op, **fields), self.clock.now())

    def event(self, event: str, **fields: Any) -> None:
        self.log.write("/procedure/events", {"event": event, **fields}, self.clock.now())

    def record_bytes(self, device: str, direction: str, data: bytes) -> None:
        self.log.write(self.topic("transport", device, "bytes"), {"dir": direction, "hex": data.hex()}, self.clock.now())

    def record_peer(self, device: str, by: str, op: str, fields: dict[str, Any]) -> None:
        """A read of stage ``device`` that device ``by`` made (:mod:`metrostand.peers`), on the stage's state topic
        with ``by``, where the engine is (the message running, or the teardown)."""
        self._record("stage", device, "state", self._msg, op, **fields, by=by)

    def record_event(self, device: str, kind: str, fields: dict[str, Any]) -> None:
        self.log.write(self.topic("device", device, "events"), {"kind": kind, "fields": fields}, self.clock.now())

    @contextlib.contextmanager
    def _call(self, m: Msg, device: str, op: str) -> Iterator[None]:
        """A DeviceError raised inside (``device``'s ``op`` at ``m``) is logged as that device's ``raised`` event."""
        try:
            yield
        except DeviceError as exc:
            self._log_fault(exc, m, device, op)
            raise

    def _log_fault(self, exc: DeviceError, m: Msg, device: str, op: str) -> None:
        """Log ``exc`` once, as a ``raised`` event of ``device`` (``op``: the call that raised it, "" unknown) at ``m``,
        in its order among the device's records: a replay raises it again there (core/replay.py)."""
        if device in self.devices and not getattr(exc, "logged", False):
            exc.logged = True  # type: ignore[attr-defined]
            self.record_event(device, "raised", {"op": op, "error": str(exc), "step_path": m.step_path, "point": m.point})

    # -- run -------------------------------------------------------------------------------------
    def run(self, messages: list[Msg], *, resume_points: list[PointRecord] | None = None) -> RunResult:
        """Execute ``messages``; with ``resume_points`` skip the points already done (and restore their state)."""
        unknown = sorted({m.command for m in messages} - set(self._handlers))
        if unknown:
            raise PluginError(f"no installed plugin handles the message command(s) {', '.join(unknown)}")
        done = {p.seq for p in resume_points or []}
        self.result.points = list(resume_points or [])
        last = max(done, default=-1)
        total = sum(1 for m in messages if m.command == "point_begin")
        self._total = total
        restore = self.result.points[-1].state if resume_points else None
        self.verdicts.planned = planned_steps(messages, self.registry) if self.registry is not None else []
        restore_signals = signals.install(self._on_signal)
        self.event("run_start", points=total, resumed_after=last if done else None)
        failure: BaseException | None = None
        spinning: dict[str, Msg] = {}  # while resuming: rate segments skipped whose rate_stop is still to come
        try:
            for m in messages:
                if restore is not None:
                    if self._skip(m, last, done):
                        if m.command == "rate_start":
                            spinning[m.device] = m
                        elif m.command == "rate_stop":
                            spinning.pop(m.device, None)
                        if m.command == "point_end" and m.point == last:
                            self._restore(restore)
                            restore = None
                            for rs in spinning.values():  # the resume point lies inside a rate segment: spin up again
                                self._handlers["rate_start"](rs)
                        continue
                if self.on_message is not None:
                    self.on_message(m)
                self._msg = m
                self._handlers[m.command](m)
                if self._interrupted.is_set():
                    self._on_interrupt(m)
            self.event("run_end", points=len(self.result.points))
        except RunAborted as exc:
            self.result.status, failure = "aborted", exc
            self.event("abort", reason=str(exc))
            raise
        except DeviceError as exc:
            self.result.status, failure = "fault", exc
            self._log_fault(exc, self._msg, exc.device, "")
            self.event("fault", device=exc.device, error=str(exc), step_path=self._msg.step_path, point=self._msg.point)
            raise
        except PluginBug as exc:
            self.result.status, failure = "fault", exc
            self.event("fault", error=str(exc))
            raise
        except BaseException as exc:
            self.result.status = "fault"
            self.event("fault", error=f"{type(exc).__name__}: {exc}")
            raise
        finally:
            if self.result.status != "completed":
                self.verdicts.ended = f"run {self.result.status}" + (f": {failure}" if failure is not None else "")
            try:
                self._write_verdict()
            except Exception as exc:  # noqa: BLE001 - the teardown runs whatever the verdict's recording does
                with contextlib.suppress(Exception):
                    self.event("verdict_error", error=f"{type(exc).__name__}: {exc}")
            self.result.teardown = self.teardown()
            if failure is not None:  # the CLI reports the teardown and the verdict with the error that ended the run
                failure.teardown = self.result.teardown  # type: ignore[attr-defined]
                failure.verdict = self.result.verdict  # type: ignore[attr-defined]
                failure.result = self.result  # type: ignore[attr-defined]
            restore_signals()
        return self.result

    def _write_verdict(self) -> None:
        """The run's verdict to the result, the run log (``/verdict/run``, metadata ``verdict``) and the live view."""
        self.result.verdict = self.verdicts.to_json()
        self.log.write("/verdict/run", self.result.verdict, self.clock.now())
        metadata = getattr(self.log, "metadata", None)
        if metadata is not None:
            metadata("verdict", {**self.verdicts.metadata(), "json": json.dumps(self.result.verdict, default=float)})
        if self.live is not None:
            self.live.verdict(self.result.verdict)

    def _judged(self, verdicts: list[MeasurementVerdict]) -> None:
        for v in verdicts:
            self.log.write("/verdict/measurement", v.to_json(), self.clock.now())
            if self.live is not None:
                self.live.measurement(self.clock.now(), v)

    def measure(self, m: Msg, name: str, value: Any, u: Any = None, k: float = DEFAULT_K) -> MeasurementVerdict:
        """Report a measurement of the step ``m`` comes from (a plugin's message handler; the step type declares
        ``name``), with its standard uncertainty ``u`` (like the value) and coverage factor ``k`` where known:
        judged against its limit, logged, shown live."""
        v = self.verdicts.measure(m.step_path, name, value, None if u is None else {"u": u, "k": k})
        self._judged([v])
        return v

    def _skip(self, m: Msg, last: int, done: set[int]) -> bool:
        """While resuming: skip completed points and what a snapshot restores (state of checkpointable devices)."""
        if m.point is not None:
            if m.point in done:
                return True
            return False
        if m.command in self.commands:
            return self.commands[m.command].on_resume != "run"
        if m.command in ("move", "light"):
            return m.device in self.checkpointable
        return True

    def _restore(self, state: dict[str, Any]) -> None:
        t = state.get("clock_s")
        advance = getattr(self.clock, "advance_to", None)
        if t is not None and advance is not None:
            advance(t)
        for name, snap in state.get("devices", {}).items():
            self.devices[name].restore(snap)
        self.event("resumed", t_s=self.clock.now())

    def snapshot(self) -> dict[str, Any]:
        return {"clock_s": self.clock.now(), "devices": {n: d.snapshot() for n, d in self.checkpointable.items()}}

    # -- interrupt --------------------------------------------------------------------------------
    def _on_signal(self, signum: int, frame: Any) -> None:
        """A stop signal (:mod:`metrostand.signals`): noted, answered at the next message boundary or at once in a wait."""
        self._signal = signum
        self._interrupted.set()

    def _on_interrupt(self, m: Msg) -> None:
        """Answer the signal noted: SIGTERM and SIGHUP abort (no one is there to ask), Ctrl-C asks when it can."""
        self._interrupted.clear()
        if self._signal != signal.SIGINT:
            raise RunAborted(f"stopped by {signals.name(self._signal)} at {m.where()}")
        ask = self.ask or (_ask_tty if _stdin_is_tty() else None)
        if ask is None:
            raise RunAborted(f"interrupted at {m.where()}")
        self.event("paused", step_path=m.step_path, point=m.point)
        answer = ask(f"interrupted at {m.where()}: [p]ause, [r]esume or [a]bort? ")
        while answer.startswith("p"):
            answer = ask("paused: [r]esume or [a]bort? ")
        if answer.startswith("a"):
            raise RunAborted(f"aborted by the operator at {m.where()}")
        self.event("resumed_by_operator", step_path=m.step_path, point=m.point)

    def teardown(self) -> TeardownReport:
        """Stop every stage (``stop()`` halts spinning axes too), switch every light source off, close the run log;
        each step runs whatever the others do. Returns which steps succeeded and which failed (also the
        ``teardown`` event's fields)."""
        report = TeardownReport()
        self._msg = TEARDOWN
        if self.on_message is not None:
            self.on_message(None)
        for name, cmd in self._ran.items():
            try:
                cmd.teardown(self)
            except Exception as exc:  # noqa: BLE001 - the teardown must reach every device
                self.event("teardown_error", command=name, error=str(exc))
        for name, st in self.stages.items():
            try:
                with self._call(TEARDOWN, name, "stop"):
                    st.stop()
                self.log.write(self.topic("stage", name, "command"), {"op": "stop", "step_path": "teardown", "point": None}, self.clock.now())
                report.done.append(f"{name} stopped")
            except Exception as exc:  # noqa: BLE001 - the teardown must reach every device
                self.event("teardown_error", device=name, error=str(exc))
                report.failed.append(f"{name} not stopped ({exc})")
        for name, light in self.lights.items():
            try:
                with self._call(TEARDOWN, name, "set"):
                    light.set_on(False)
                    self._log_light(name, light, {"on": False}, TEARDOWN)
                report.done.append(f"{name} off")
            except Exception as exc:  # noqa: BLE001
                self.event("teardown_error", device=name, error=str(exc))
                report.failed.append(f"{name} not switched off ({exc})")
        self.event("teardown", status=self.result.status, done=list(report.done), failed=list(report.failed))
        try:
            self.log.close()
            report.done.append("run log closed")
        except Exception as exc:  # noqa: BLE001 - reported with the rest
            report.failed.append(f"run log not closed ({exc})")
        return report

    # -- handlers ---------------------------------------------------------------------------------
    def _move(self, m: Msg) -> None:
        stage = self.stages[m.device]
        targets = m.args["targets"]
        self._record("stage", m.device, "command", m, "move", targets=targets)
        with self._call(m, m.device, "move"):
            stage.move_to(targets).wait(None)
        if self._cur is not None:
            self._cur.commanded_deg.update(targets)
        if self.live is not None:
            self.live.stage(self.clock.now(), m.device, targets)

    def _sleep(self, m: Msg) -> None:
        self._wait(m, m.args["seconds"])

    def _wait(self, m: Msg, seconds: float) -> None:
        """Let ``seconds`` pass on the stand's clock. On the wall clock a stop signal ends the wait at once and is
        answered there (an abort stops a stage now, not at the end of a 60 s rate segment); after a resume the rest
        of the wait passes."""
        if not isinstance(self.clock, WallClock):
            self.clock.sleep(seconds)
            return
        end = self.clock.now() + seconds
        while (left := end - self.clock.now()) > 0:
            self.clock.sleep(left, wake=self._interrupted)
            if self._interrupted.is_set():
                self._on_interrupt(m)

    def _rate_stage(self, m: Msg) -> Any:
        stage = self.stages[m.device]
        if not isinstance(stage, RateStage):  # the plan refuses this before anything moves
            raise DeviceError(m.device, f"{m.where()}: this stage has no rate mode")
        return stage

    def _rate_start(self, m: Msg) -> None:
        """Ramp to the rates and wait until each axis runs at its rate; the rates it then reports are logged."""
        stage = self._rate_stage(m)
        rates = m.args["rates"]
        self._record("stage", m.device, "command", m, "rate_start", rates=rates)
        with self._call(m, m.device, "rate_start"):
            stage.start_rate(rates).wait(None)
        self._at_rate[m.device] = self.clock.now()
        with self._call(m, m.device, "rate"):
            actual = stage.rate()
        self._record("stage", m.device, "state", m, "rate", rates_deg_s=actual)

    def _rate_hold(self, m: Msg) -> None:
        """Wait until the stage has run ``seconds`` at its rates (nothing if its captures took longer)."""
        left = self._at_rate.get(m.device, self.clock.now()) + m.args["seconds"] - self.clock.now()
        if left > 0:
            self._wait(m, left)

    def _rate_stop(self, m: Msg) -> None:
        stage = self._rate_stage(m)
        axes = m.args["axes"]
        self._record("stage", m.device, "command", m, "rate_stop", axes=axes)
        with self._call(m, m.device, "rate_stop"):
            stage.stop_rate(axes).wait(None)
        self._at_rate.pop(m.device, None)

    def _read_stages(self, m: Msg) -> dict[str, float]:
        angles: dict[str, float] = {}
        for name, st in self.stages.items():
            with self._call(m, name, "position"):
                pos = st.position()
            self._record("stage", name, "state", m, "position", angles_deg=pos)
            angles.update(pos)
        return angles

    def describe(self, device: str) -> list[Channel]:
        """The sensor's channels (asked once per run)."""
        channels = self._channels.get(device)
        if channels is None:
            with plugin_code(self.stand.spec.plugin_of(device, "describe()")):
                channels = self._channels[device] = list(self.devices[device].describe())
            self.log.describe_readings(self.topic("sensor", device, "readings"), channels)
        return channels

    def _capture(self, m: Msg) -> None:
        angles = self._read_stages(m)
        channels = self.describe(m.device)
        with self._call(m, m.device, "capture"):
            try:
                with plugin_code(self.stand.spec.plugin_of(m.device, "capture"), expected=(ValueError,)):
                    blocks = self.devices[m.device].capture(m.args["frames"])
                readings = [conform(r, channels) for r in blocks]
            except ValueError as exc:  # data that does not fit its describe(), or the driver refusing what it read
                raise DeviceError(m.device, str(exc)) from None
        head = self._head(m, "capture", n=m.args["frames"])
        self.log.write_bytes(self.topic("sensor", m.device, "readings"), encode_capture(channels, readings, head), self.clock.now())
        if self._cur is not None:
            self._cur.angles_deg = angles
            self._cur.readings.extend(readings)
        if self.live is not None:
            self.live.readings(self.clock.now(), m.device, channels, readings)

    def _log_light(self, name: str, light: Any, args: dict[str, Any], m: Msg) -> None:
        st = light.state()
        self._record("light", name, "state", m, "set", **args, state={"on": st.on, "level": st.level})

    def _light(self, m: Msg) -> None:
        light = self.lights[m.device]
        with self._call(m, m.device, "set"):
            if "level" in m.args:
                light.set_level(m.args["level"])
            if "on" in m.args:
                light.set_on(m.args["on"])
            self._log_light(m.device, light, m.args, m)

    def _point_begin(self, m: Msg) -> None:
        self._cur = PointRecord(seq=m.point, tags=dict(m.args["tags"]), angles_deg={}, step_path=m.step_path)

    def _point_end(self, m: Msg) -> None:
        p, self._cur = self._cur, None
        p.t_end_s = self.clock.now()
        p.state = self.snapshot()
        self.result.points.append(p)
        self.log.write("/run/point", p.to_json(), p.t_end_s)
        self.log.flush()
        if self.live is not None:
            self.live.point(p)
        if self.progress is not None:
            self.progress(len(self.result.points), self._total)

    @property
    def current(self) -> PointRecord | None:
        """The point in progress (``None`` between points)."""
        return self._cur

    def _plugin_command(self, cmd: Any, m: Msg) -> None:
        if cmd.teardown is not None:
            self._ran.setdefault(cmd.name, cmd)
        cmd.run(self, m)

    def _checkpoint(self, m: Msg) -> None:
        self.event("checkpoint", label=m.args.get("label", ""), step_path=m.step_path, points=len(self.result.points))
        self.log.flush()

    def _context(self, m: Msg) -> tuple[Any, AnalysisContext]:
        """The analysis an ``analysis`` message names and its context."""
        analysis = self.registry.analysis(m.args["name"])
        section = analysis.nominal.key if analysis.nominal is not None else None
        return analysis, AnalysisContext(self.stand.spec.data, self.params, self.out_dir, self.stand.seed, m.args.get("args") or {},
                                         self.stand.spec.nominal(section) if section else None, self.base_dir,
                                         dict(self.verdicts.unit))

    def check_analyses(self, messages: list[Msg]) -> None:
        """Each analysis' ``check`` before anything moves (a UserError refuses the run)."""
        for m in messages:
            if m.command == "analysis":
                analysis, ctx = self._context(m)
                if analysis.check is not None:
                    analysis.check(ctx)

    def _analysis(self, m: Msg) -> None:
        name = m.args["name"]
        analysis, ctx = self._context(m)
        self.event("analysis_start", name=name, step_path=m.step_path)
        try:
            raw = analysis.run(self.result.points, ctx)
            values = analysis.values(raw) if analysis.measurements else {}  # judged as returned: a NaN is an error
            uncertainties = analysis.uncertainties(raw) if analysis.measurements else {}
        except (RunAborted, DeviceError):
            raise
        except Exception as exc:  # noqa: BLE001 - an analysis that raises is the step's verdict ERROR; the run goes on
            text = str(exc) if isinstance(exc, UserError) else f"{type(exc).__name__}: {exc}"
            self._analysis_failed(m, f"analysis {name} raised {text}", traceback.format_exc())
            return
        result = json_values(raw)  # numpy values as numbers, NaN as null
        try:
            json.dumps(result, allow_nan=False)  # what the log, the live view and the json file take
        except (TypeError, ValueError) as exc:
            self._analysis_failed(m, f"analysis {name} returned a result that is no JSON ({exc})", "")
            return
        self._judged(self.verdicts.record(m.step_path, values, uncertainties))
        self.result.analyses[name] = result
        self.log.write(f"/analysis/{name}", result, self.clock.now())
        if m.args.get("json"):
            path = Path(m.args["json"])
            path = path if path.is_absolute() else self.out_dir / path
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(json.dumps(result, indent=2, default=float) + "\n", encoding="utf-8")
        if self.live is not None:
            self.live.analysis(name, result, self.result.points)
        self.log.flush()

    def _analysis_failed(self, m: Msg, text: str, trace: str) -> None:
        """An analysis that failed (``text``: how) is its step's verdict ERROR: logged, judged; the run goes on."""
        self.event("analysis_error", name=m.args["name"], step_path=m.step_path, error=text, traceback=trace)
        self._judged(self.verdicts.error(m.step_path, text))
        self.log.flush()

    def _report(self, m: Msg) -> None:
        text = summary(self.result, m.args.get("title") or "run summary", self.registry)
        self.result.reports.append(text)
        say(text)  # its reader gone (| head) ends no run
        if m.args.get("path"):
            path = Path(m.args["path"])
            path = path if path.is_absolute() else self.out_dir / path
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(text + "\n", encoding="utf-8")


def summary(result: RunResult, title: str, registry: Registry | None = None) -> str:
    """Points per tags (``index`` aside) and role, and each analysis' result (its own summary lines when it has them)."""
    counts: dict[tuple[str, str], int] = {}
    for p in result.points:
        group = ", ".join(f"{k} {v}" for k, v in p.tags.items() if k not in ("index", "role")) or "untagged"
        counts[(group, p.role)] = counts.get((group, p.role), 0) + 1
    lines = [f"# {title}", f"points: {len(result.points)}"]
    lines += [f"  {group}: {n} {role}" for (group, role), n in sorted(counts.items())]
    for name, res in result.analyses.items():
        lines.append(f"analysis {name}:")
        summarize = registry.analysis(name).summarize if registry is not None else None
        if summarize is not None:
            lines += [f"  {line}" for line in summarize(res)]
        else:
            lines += [f"  {k}: {v}" for k, v in res.items() if isinstance(v, (int, float, str, bool))]
    return "\n".join(lines)


def _ask_tty(prompt: str) -> str:
    try:
        return input(prompt).strip().lower() or "r"
    except EOFError:
        return "a"


def _stdin_is_tty() -> bool:
    try:
        return sys.stdin is not None and sys.stdin.isatty()
    except (AttributeError, ValueError, OSError):
        return False
