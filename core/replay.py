"""Replay: re-run a recorded procedure against devices that answer with the recorded responses.

The run log holds, per device and in order, every exchange the engine had with it (``/stage/<n>/command``
moves, rate starts and rate stops, stops, ``/stage/<n>/state`` position, latched position (``position_at``) and rate reads, ``/light/<n>/state`` settings,
``/sensor/<n>/readings`` captures, or ``/sensor/<n>/frames`` in logs written before generic readings).
:func:`tapes_from_log` turns them into one :class:`Tape` per device;
replay devices pop the next exchange on every call and raise :class:`Divergence` (naming the engine's
step path and point, and the recorded ones) as soon as the engine issues something else. A stage read
another device made through ``ctx.peer`` (``by``, :mod:`metrostand.peers`) is expected from that device;
one it does not make again (core's generic replay sensor runs no code) is made on its behalf in its place.

Seam for hardware drivers: a device is built by a *replay factory* ``(settings, ctx, tape) -> device``
(:class:`~metrostand.hooks.ReplayFactory`, through the ``metrostand_replay_factories`` hook). Core's,
by role (stage, light, sensor: :class:`ReplayStage`, :class:`ReplayLight`, :class:`ReplaySensor`),
answer from the decoded exchanges. A hardware plugin can instead build its real driver on a transport
that plays back ``tape.transport`` (the device's recorded ``/transport/<n>/bytes``, ``(direction,
bytes)`` in order: answer each write with the next recorded ``rx`` bytes), so that the recorded raw
bytes are parsed again by the real driver; it registers such a factory for its ``<kind>/<plugin>``.

A replay runs on a simulated clock: the runner's settles and the drivers' status polling advance it
without waiting (the recorded answers decide when a move is done), so a hardware recording replays in
CPU time. A run that ended in a device fault logged the engine's call that raised it (a ``raised`` event of
the device); the replay must end in a fault of the same device at the same step and point: core's devices
raise the recorded one at that call (:meth:`Tape.fault`), a driver on its bytes raises it again from them.
What a driver decides from wall time between polls (an axis stuck for ``stall_s``, a move timeout) is not
reproduced on the bytes: the replay of a run that ended in such a fault diverges there.
"""
from __future__ import annotations

import json
import math
import tempfile
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from .clock import SimClock
from .devices import AxisLimits, Identity, LightState
from .peers import caller
from .readings import Channel, legacy_readings
from .runlog import RunLogReader
from .stand import DeprecatedStandKey, load_stand
from .status import DeviceError, Status


@dataclass
class Exchange:
    op: str
    args: dict[str, Any]
    response: Any
    step_path: str
    point: int | None
    by: str = ""  # the device that made this stage read through its ctx.peer ("": the engine; metrostand.peers)

    def describe(self) -> str:
        where = f"step {self.step_path}" + ("" if self.point is None else f", point {self.point}")
        return f"{self.op} {json.dumps(self.args, sort_keys=True)}{f' by {self.by}' if self.by else ''} ({where})"


class Divergence(DeviceError):
    """The engine issued a command that differs from the recording (or the recording has more)."""

    def __init__(self, device: str, message: str, step_path: str = "", point: int | None = None):
        super().__init__(device, message)
        self.step_path = step_path
        self.point = point


@dataclass
class Tape:
    """The recorded exchanges of one device and a cursor; ``where()`` names the engine's current message."""

    device: str
    exchanges: list[Exchange] = field(default_factory=list)
    transport: list[tuple[str, bytes]] = field(default_factory=list)
    # positions in ``transport`` where the driver gave up waiting for a reply (a "no reply" or, Modbus,
    # "no valid reply" retry event):
    # what arrived before such a position came after the driver's read timeout
    timeouts: list[int] = field(default_factory=list)
    where: Callable[[], tuple[str, int | None]] = lambda: ("", None)
    info: dict[str, Any] = field(default_factory=dict)  # identity and limits recorded in the ``devices`` metadata
    channels: list[Channel] = field(default_factory=list)  # a sensor's recorded describe()
    first: list[Divergence] = field(default_factory=list)  # shared by a replay's tapes: the first divergence, even if caught
    pos: int = 0
    # (by, device) -> device as ``by`` sees it through its ctx.peer: makes, and records, the reads a peer does not make again
    peer_view: Callable[[str, str], Any] | None = None
    faulting: Exception | None = None  # the run's fault a byte-level driver is to raise again now (transport/replaying.py)

    def expect(self, op: str, args: dict[str, Any] | None = None) -> Exchange:
        """The next exchange, which must be ``op`` (with ``args``) made by the caller (the engine, or the peer
        whose read is in progress); recorded reads of other peers before it are made first, on their behalf."""
        by = caller()
        self.catch_up(by)
        faulted = self._past_faults()
        step, point = self.where()
        here = "the teardown" if step == "teardown" else f"step {step}" + ("" if point is None else f", point {point}")
        got = f"{op} {json.dumps(args or {}, sort_keys=True)}{f' by {by}' if by else ''}"
        ex = self.exchanges[self.pos] if self.pos < len(self.exchanges) else None
        if (ex is None or ex.op != op or ex.by != by or (args is not None and ex.args != args)
                or (step == "teardown") != (ex.step_path == "teardown")):
            has = ex.describe() if ex else "no more commands"
            if faulted is not None:  # the replay did not fault where the run did (a decision on wall time, docs/hardware.md)
                has += f", after the run's fault at {faulted.describe()}: {faulted.response}"
            div = Divergence(self.device, f"first divergence at {here}: the engine issued {got}, the recording has {has}", step, point)
            if not self.first:
                self.first.append(div)
            raise div
        self.pos += 1
        return ex

    def catch_up(self, by: str = "") -> None:
        """Make the recorded stage reads of peers other than ``by`` that come next (a peer replayed by core's
        generic device does not run its code, so does not read its stage again) through their view of this device
        (recorded as theirs): a byte-level replayed driver then reads their bytes where the run did."""
        while self.pos < len(self.exchanges) and self.exchanges[self.pos].by not in ("", by) and self.peer_view is not None:
            ex = self.exchanges[self.pos]
            getattr(self.peer_view(ex.by, self.device), ex.op)(**ex.args)

    def fault(self, op: str) -> DeviceError | None:
        """The device's recorded fault if the run's ``op`` call raised it here (a ``raised`` event of that op, or of
        an unknown one, next on the tape), taken off the tape; else None. Core's replay devices raise it."""
        self.catch_up(caller())
        ex = self.exchanges[self.pos] if self.pos < len(self.exchanges) else None
        if ex is None or ex.op != "fault" or ex.args["op"] not in ("", op):
            return None
        self.pos += 1
        return DeviceError(self.device, str(ex.response).removeprefix(f"{self.device}: "))

    def _past_faults(self) -> Exchange | None:
        """Step over the fault events at the cursor (a byte-level driver raises its faults again from the recorded
        bytes itself, without asking the tape); returns the last one."""
        last = None
        while self.pos < len(self.exchanges) and self.exchanges[self.pos].op == "fault":
            last = self.exchanges[self.pos]
            self.pos += 1
        return last

    def rest(self) -> list[Exchange]:
        """The exchanges the engine has not issued (fault events aside)."""
        return [ex for ex in self.exchanges[self.pos:] if ex.op != "fault"]


def tapes_from_log(reader: RunLogReader) -> dict[str, Tape]:
    tapes: dict[str, Tape] = {}
    legacy: dict[str, list[Exchange]] = {}
    for topic, _, data in reader.messages:
        parts = topic.strip("/").split("/")
        if len(parts) != 3:
            continue
        cls, dev, leaf = parts
        if cls == "transport":
            d = json.loads(data)
            tapes.setdefault(dev, Tape(dev)).transport.append((d["dir"], bytes.fromhex(d["hex"])))
            continue
        if (cls, leaf) == ("device", "events"):
            d = json.loads(data)
            if d["kind"] == "raised":  # a call of the engine's raised this fault (core/runner.py): a replay raises it there
                f = d["fields"]
                tapes.setdefault(dev, Tape(dev)).exchanges.append(
                    Exchange("fault", {"op": f.get("op", "")}, f.get("error", ""), f.get("step_path", ""), f.get("point")))
            elif d["kind"] == "retry" and str(d["fields"].get("reason", "")).startswith(("no reply", "no valid reply")):
                tape = tapes.setdefault(dev, Tape(dev))
                tape.timeouts.append(len(tape.transport))
            continue
        if (cls, leaf) == ("sensor", "readings"):
            head, channels, readings = reader.readings(topic, data)
            tape = tapes.setdefault(dev, Tape(dev))
            tape.channels = channels
            tape.exchanges.append(Exchange("capture", {"frames": head["n"]}, readings, head["step_path"], head["point"]))
            continue
        if (cls, leaf) not in (("stage", "command"), ("stage", "state"), ("light", "state"), ("sensor", "frames")):
            continue
        d = json.loads(data)
        op = d["op"]
        if op == "move":
            ex = Exchange(op, {"targets": d["targets"]}, None, d["step_path"], d["point"])
        elif op == "position":
            ex = Exchange(op, {}, d["angles_deg"], d["step_path"], d["point"])
        elif op == "rate_start":
            ex = Exchange(op, {"rates": d["rates"]}, None, d["step_path"], d["point"])
        elif op == "rate":
            ex = Exchange(op, {}, d["rates_deg_s"], d["step_path"], d["point"])
        elif op == "position_at":
            ex = Exchange(op, {"t_s": d["t_s"]}, d["angles_deg"], d["step_path"], d["point"])
        elif op == "rate_stop":
            ex = Exchange(op, {"axes": d["axes"]}, None, d["step_path"], d["point"])
        elif op == "capture":  # a log written before generic readings: JSON frames, converted below
            ex = Exchange(op, {"frames": d["n"]}, d["frames"], d["step_path"], d["point"])
            legacy.setdefault(dev, []).append(ex)
        elif op == "set":
            ex = Exchange(op, {k: d[k] for k in ("on", "level") if k in d}, d["state"], d["step_path"], d["point"])
        else:
            ex = Exchange(op, {}, None, d.get("step_path", ""), d.get("point"))
        ex.by = d.get("by", "")
        tapes.setdefault(dev, Tape(dev)).exchanges.append(ex)
    for dev, exchanges in legacy.items():
        tapes[dev].channels, converted = legacy_readings(ex.response for ex in exchanges)
        for ex, readings in zip(exchanges, converted):
            ex.response = readings
    return tapes


class ReplayStage:
    """A RotaryStage (and RateStage, LatchingStage) answering from its tape, with the recorded stage's limits; a call
    that raised in the run raises its recorded fault."""

    axes = rate_axes = ("outer", "middle", "inner")

    def __init__(self, name: str, tape: Tape):
        self.name, self.tape = name, tape
        self.limits = {a: AxisLimits(**lim) for a, lim in tape.info.get("limits", {}).items()}

    def identify(self) -> Identity:
        return Identity("metrostand", "replay")

    def _read(self, op: str, args: dict[str, Any] | None = None) -> dict[str, float]:
        _raise(self.tape.fault(op))
        return dict(self.tape.expect(op, args).response)

    def _command(self, op: str, args: dict[str, Any]) -> Status:
        self.tape.expect(op, args)
        return _status(self.tape.fault(op))

    def move_to(self, targets: dict[str, float]) -> Status:
        return self._command("move", {"targets": dict(targets)})

    def position(self) -> dict[str, float]:
        return self._read("position")

    def position_at(self, t_s: float) -> dict[str, float]:
        return self._read("position_at", {"t_s": t_s})

    def stop(self) -> None:
        _raise(self.tape.fault("stop"))
        self.tape.expect("stop")

    def on_target(self) -> bool:
        return True

    def start_rate(self, rates: dict[str, float]) -> Status:
        return self._command("rate_start", {"rates": dict(rates)})

    def rate(self) -> dict[str, float]:
        return self._read("rate")

    def stop_rate(self, axes: list[str]) -> Status:
        return self._command("rate_stop", {"axes": list(axes)})

    def close(self) -> None: ...


def _raise(fault: DeviceError | None) -> None:
    if fault is not None:
        raise fault


def _status(fault: DeviceError | None) -> Status:
    """A finished status, failed with ``fault`` if there is one (the run's wait raised it)."""
    status = Status()
    if fault is None:
        status.set_finished()
    else:
        status.set_exception(fault)
    return status


class ReplayLight:
    """A LightSource: the settings made since the last ``state()`` are checked against one recorded ``set``."""

    def __init__(self, name: str, tape: Tape):
        self.name, self.tape = name, tape
        self._pending: dict[str, Any] = {}

    def identify(self) -> Identity:
        return Identity("metrostand", "replay")

    def set_on(self, on: bool) -> None:
        self._pending["on"] = on

    def set_level(self, level: float) -> None:
        self._pending["level"] = level

    def state(self) -> LightState:
        _raise(self.tape.fault("set"))
        ex = self.tape.expect("set", self._pending)
        self._pending = {}
        return LightState(ex.response["on"], ex.response["level"])

    def close(self) -> None: ...


class ReplaySensor:
    """A Sensor with the recorded description, returning the recorded readings of each capture."""

    def __init__(self, name: str, tape: Tape):
        self.name, self.tape = name, tape

    def identify(self) -> Identity:
        return Identity("metrostand", "replay")

    def describe(self) -> list[Channel]:
        return list(self.tape.channels)

    def capture(self, n_frames: int) -> list:
        _raise(self.tape.fault("capture"))
        return self.tape.expect("capture", {"frames": n_frames}).response

    def close(self) -> None: ...


@dataclass
class ReplayReport:
    divergence: str | None
    analysis_diffs: list[str]
    points: int
    verdict_diffs: list[str] = field(default_factory=list)
    verdict: str | None = None  # the replayed run's outcome (None: the recording has no verdict)
    fault: str | None = None  # the device fault the run ended in, which the replay ended in too

    @property
    def ok(self) -> bool:
        return self.divergence is None and not self.analysis_diffs and not self.verdict_diffs


def _verdict_key(record: dict[str, Any]) -> dict[str, Any]:
    """What a replay must reproduce of a verdict: the run's outcome and each measurement's outcome and value."""
    return {"outcome": record["outcome"], "measurements": {f"{v['step_path']} {v['name']}": {"outcome": v["outcome"], "value": v["value"]}
                                                          for v in record["measurements"]}}


def verdict_diffs(recorded: dict[str, Any] | None, replayed: dict[str, Any]) -> list[str]:
    """Differences between a recorded and a replayed verdict (none when the recording has none)."""
    if recorded is None:
        return []
    return [f"verdict{d}" for d in compare(_verdict_key(recorded), _verdict_key(replayed), rtol=ANALYSIS_RTOL)]


ANALYSIS_RTOL = 1e-5
"""Relative tolerance of re-run analysis results. Commands are compared exactly; a fitted covariance
of a poorly conditioned problem (the small regression grid: condition number ~1e10) changes by up to
~2e-6 relative with the BLAS thread count alone, so exact agreement would test the BLAS build."""


def _timing(key: Any) -> bool:
    """Wall-clock timings (``seconds``, ``*_seconds``) differ between runs and are not compared."""
    return isinstance(key, str) and (key == "seconds" or key.endswith("_seconds"))


def compare(a: Any, b: Any, path: str = "", rtol: float = 1e-9, atol: float = 1e-12) -> list[str]:
    """Differences between two JSON-like values (numbers within rtol/atol; timings ignored)."""
    if isinstance(a, dict) and isinstance(b, dict):
        out = [f"{path}.{k}: only in {'recording' if k in a else 'replay'}" for k in set(a) ^ set(b)]
        for k in sorted(set(a) & set(b), key=str):
            if _timing(k):
                continue
            out += compare(a[k], b[k], f"{path}.{k}", rtol, atol)
        return out
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return [f"{path}: length {len(a)} recorded, {len(b)} replayed"]
        return [d for i, (x, y) in enumerate(zip(a, b)) for d in compare(x, y, f"{path}[{i}]", rtol, atol)]
    if isinstance(a, (int, float)) and isinstance(b, (int, float)) and not isinstance(a, bool):
        if a == b or (math.isnan(a) and math.isnan(b)) or abs(a - b) <= atol + rtol * abs(a):
            return []
        return [f"{path}: {a!r} recorded, {b!r} replayed"]
    return [] if a == b else [f"{path}: {a!r} recorded, {b!r} replayed"]


def replay(run_log: str | Path, *, procedure: str | Path | None = None, registry: Any = None,
           out: str | Path | None = None) -> ReplayReport:
    """Replay ``run_log`` (optionally with an edited procedure file) and compare commands and analyses."""
    from .registry import default_registry
    from .runner import RunAborted
    from .session import run_procedure

    registry = registry or default_registry()
    reader = RunLogReader(run_log)
    info = reader.require_run()
    damage = reader.damage()
    if damage is not None:  # its recorded exchanges stop mid-point: the replay would diverge there
        raise damage
    tapes = tapes_from_log(reader)
    current: dict[str, Any] = {"msg": None, "last": None}  # the message running; the last one that ran
    first: list[Divergence] = []

    def where() -> tuple[str, int | None]:
        m = current["msg"]
        return (m.step_path, m.point) if m is not None else ("teardown", None)

    def on_message(m: Any) -> None:
        """The engine starts ``m`` (None: the teardown): first the stage reads peers made in the message that
        ended and did not make again here (core's generic sensor), at that message."""
        try:
            for tape in tapes.values():
                tape.catch_up()
        except Divergence:
            if m is not None:
                raise  # the teardown runs whatever happened (``first`` keeps the divergence)
        current["msg"] = m
        current["last"] = m or current["last"]

    with tempfile.TemporaryDirectory() as tmp, warnings.catch_warnings():
        # a recording's stand file is as it was written: an older form is expected, not worth a warning
        warnings.simplefilter("ignore", DeprecatedStandKey)
        tmpd = Path(tmp)
        stand_path = tmpd / "stand.yaml"
        stand_path.write_bytes(reader.attachments["stand"])
        proc_path = Path(procedure) if procedure else tmpd / "procedure.yaml"
        if not procedure:
            proc_path.write_bytes(reader.attachments["procedure"])
        spec = load_stand(stand_path, registry)
        factories = {}
        contexts: dict[str, Any] = {}  # device name -> its DeviceContext in the replay
        for name, dev in spec.devices.items():
            tape = tapes.setdefault(name, Tape(name))
            tape.where, tape.first = where, first
            tape.info = json.loads(reader.metadata.get("devices", {}).get(name, "{}"))
            make = registry.replay_factory(f"{dev['kind']}/{dev['plugin']}", spec.role(name)).make
            tape.peer_view = lambda by, device: contexts[by].peer(device)
            factories[name] = lambda s, ctx, make=make, tape=tape: make(s, contexts.setdefault(ctx.name, ctx), tape)
        from .procedure import load_procedure

        base_dir = None if procedure else info.get("procedure_dir")  # the recorded procedure's data sheet and files
        known = load_procedure(proc_path, registry, base_dir=base_dir).parameters
        recorded_verdict = reader.verdict()
        serial = (((recorded_verdict or {}).get("unit_under_test") or {}).get("serial")
                  or (info.get("unit_under_test") or {}).get("serial") or None)  # the unit the run recorded
        params = {k: v for k, v in info["parameters"].items() if k in known}
        divergence = None
        result = fault = None
        try:
            # on a simulated clock: settles and the drivers' polling cost no wall time (the recorded
            # answers decide when a move is done)
            result, _ = run_procedure(proc_path, stand_path, registry=registry, out=out or tmpd / "replay.mcap", sets=params,
                                      seed=info["seed"], factories=factories, on_message=on_message,
                                      clock=SimClock(), serial=serial, base_dir=base_dir)
        except (Divergence, RunAborted) as exc:
            divergence = str(exc)
        except DeviceError as exc:  # the replayed run ended in a device fault (the runner's teardown has run)
            result, fault = getattr(exc, "result", None), exc
        if first:
            divergence = str(first[0])
        if divergence is None:
            divergence = fault_divergence(recorded_fault(reader), fault, current["last"])
        if divergence is None:
            for tape in tapes.values():
                rest = tape.rest()
                if rest:
                    divergence = f"{tape.device}: first divergence: the engine finished, the recording still has {rest[0].describe()}"
                    break
    diffs: list[str] = []
    if divergence is None and result is not None:
        recorded = {t[len("/analysis/"):]: json.loads(d) for t, _, d in reader.messages if t.startswith("/analysis/")}
        for name, res in recorded.items():
            if name not in result.analyses:
                diffs.append(f"analysis {name}: recorded, not re-run")
            else:  # a result key the recording lacks (added to the analysis since; a calibration's sensor) is not compared
                again = json.loads(json.dumps(result.analyses[name], default=float))
                newer = {k: v for k, v in again.items() if k in res} if isinstance(res, dict) and isinstance(again, dict) else again
                diffs += [f"analysis {name}{d}" for d in compare(res, newer, rtol=ANALYSIS_RTOL)]
    vdiffs = verdict_diffs(recorded_verdict, result.verdict) if divergence is None and result is not None else []
    return ReplayReport(divergence, diffs, len(result.points) if result else 0, vdiffs,
                        result.verdict.get("outcome") if result is not None and recorded_verdict else None,
                        str(fault) if fault is not None and divergence is None else None)


def recorded_fault(reader: RunLogReader) -> dict[str, Any] | None:
    """The run's ``fault`` event (``device``, ``error``; ``step_path`` and ``point`` in logs since they are
    recorded), or None when it did not end in a device fault."""
    return next((e for e in reader.iter_topic("/procedure/events") if e.get("event") == "fault" and "device" in e), None)


def fault_divergence(recorded: dict[str, Any] | None, fault: DeviceError | None, msg: Any) -> str | None:
    """How the replay's end differs from the run's as to device faults (``fault``: the one the replay ended in,
    raised at message ``msg``); None when neither faulted, or both on the same device at the same step and point."""
    where = "" if msg is None else f" at {msg.where()}"
    if recorded is None:
        return None if fault is None else f"{fault.device}: the replay ended in a device fault{where} the run did not have: {fault}"
    at = f" at step {recorded['step_path']}" + ("" if recorded.get("point") is None else f", point {recorded['point']}") \
        if "step_path" in recorded else ""
    if fault is None:
        return f"{recorded['device']}: the run ended in a device fault{at} the replay did not reproduce: {recorded['error']}"
    same_place = "step_path" not in recorded or (msg is not None and (msg.step_path, msg.point) == (recorded["step_path"], recorded.get("point")))
    if fault.device != recorded["device"] or not same_place:
        return f"{fault.device}: the replay ended in a device fault{where} ({fault}), the run in one{at} ({recorded['error']})"
    return None
