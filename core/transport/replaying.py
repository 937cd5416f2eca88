"""Replay of hardware drivers: the real driver code re-parses the raw bytes a run log recorded.

A hardware plugin's replay factory ``(settings, ctx, tape)`` (a :class:`~metrostand.hooks.ReplayFactory`
for its ``<kind>/<plugin>``, returned by its ``metrostand_replay_factories`` hook; docs/writing-a-driver.md)
builds its real driver on a transport that plays back ``tape.transport`` (:func:`replayed_line` for a line
protocol, :func:`replayed_stream` for a frame stream) and wraps it here: the engine's calls are checked against the recorded exchanges
(as the default replay devices check them), and what the driver parses out of the recorded bytes
must equal what the run recorded (angles, lamp state, frames). Any difference, or the driver writing
other bytes than the recording holds, is a :class:`~metrostand.replay.Divergence` naming the step and
point. Identity is the recorded one: the run identified its devices before its log took bytes. Where
the run's call raised a device fault, the driver must raise one again from the recorded bytes.
"""
from __future__ import annotations

from typing import Any, Callable, Mapping, TypeVar

from ..devices import Identity, LightState
from ..readings import conform, encode_capture
from ..status import DeviceError, Status

T = TypeVar("T")


def divergence(tape: Any, what: str, replace: bool = False) -> Exception:
    """A Divergence at the engine's current step (kept as the replay's first, if it is; with ``replace``, instead
    of the first, which it explains)."""
    from ..peers import caller
    from ..replay import Divergence

    step, point = tape.where()
    here = "the teardown" if step == "teardown" else f"step {step}" + ("" if point is None else f", point {point}")
    here += f" (in a stage read by {caller()})" if caller() else ""
    div = Divergence(tape.device, f"first divergence at {here}: {what}", step, point)
    if replace:
        tape.first.clear()
    if not tape.first:
        tape.first.append(div)
    return div


def offline(settings: Mapping[str, Any]) -> dict[str, Any]:
    """A device's settings without its ``emulator`` (a replay starts none)."""
    return {k: v for k, v in settings.items() if k != "emulator"}


class _Replayed:
    def __init__(self, driver: Any, tape: Any, finished: Callable[[], bool] = lambda: True):
        self.driver, self.tape, self.name = driver, tape, tape.device
        self._finished = finished

    def identify(self) -> Identity:
        return Identity(**self.tape.info.get("identity", {"vendor": "replay", "model": self.name}))

    def _same(self, what: str, recorded: Any, parsed: Any) -> None:
        from ..replay import compare

        diffs = compare(recorded, parsed, rtol=0.0, atol=0.0)
        if diffs:
            raise divergence(self.tape, f"the driver parsed {what} differently from the recorded bytes: {'; '.join(diffs[:3])}")

    def _read(self, op: str, what: str, read: Callable[[], T], args: dict[str, Any] | None = None) -> T:
        """The driver's ``read()`` where the run recorded ``op``: it must parse ``what`` as recorded (or raise the
        fault the run's ``op`` raised there)."""
        fault = self.tape.fault(op)
        if fault is not None:
            return self._faults(op, fault, read)
        ex = self.tape.expect(op, args)
        got = read()
        self._same(what, ex.response, got)
        return got

    def _faults(self, op: str, fault: Exception, call: Callable[[], T]) -> T:
        """``call()`` where the run's ``op`` raised ``fault``: the driver must raise a DeviceError again from the
        recorded bytes (a bad reply, no reply); returning, or leaving the recorded bytes, is a divergence."""
        from ..replay import Divergence

        self.tape.faulting = fault
        try:
            call()
        except Divergence as exc:  # a decision on wall time (stuck after stall_s, a timeout) is not on the tape
            why = str(exc).split(": ", 2)[-1]  # what the driver did, without device and place
            raise divergence(self.tape, f"the run's {op} raised {fault} here; the replayed driver went on past the recorded "
                                        f"bytes ({why}): a fault decided on wall time (an axis stuck for stall_s, a timeout) "
                                        "is not reproduced (docs/hardware.md)", replace=True) from None
        except DeviceError:
            raise
        finally:
            self.tape.faulting = None
        raise divergence(self.tape, f"the run's {op} raised {fault} here, the replayed driver's did not")

    def _command(self, op: str, args: dict[str, Any], start: Callable[[], Status]) -> Status:
        """The driver starts ``op`` (a move, a rate start or stop) as recorded; its status raises again the fault
        the run's wait raised."""
        self.tape.expect(op, args)
        fault = self.tape.fault(op)
        if fault is None:
            return start()
        status = Status(waiter=lambda timeout: self._faults(op, fault, lambda: start().wait(timeout)))
        return status

    def close(self) -> None:
        self.driver.close()
        if not self._finished():
            divergence(self.tape, "the engine finished, the recorded transport bytes are not all read")


class ReplayedStage(_Replayed):
    @property
    def axes(self) -> tuple[str, ...]:
        return self.driver.axes

    @property
    def limits(self) -> dict[str, Any]:
        return self.driver.limits

    def move_to(self, targets: Mapping[str, float]) -> Any:
        return self._command("move", {"targets": dict(targets)}, lambda: self.driver.move_to(targets))

    def position(self) -> dict[str, float]:
        return self._read("position", "the position", self.driver.position)

    def stop(self) -> None:
        fault = self.tape.fault("stop")
        if fault is not None:
            return self._faults("stop", fault, self.driver.stop)
        self.tape.expect("stop")
        self.driver.stop()

    def on_target(self) -> bool:
        return self.driver.on_target()

    @property
    def rate_axes(self) -> tuple[str, ...]:
        return getattr(self.driver, "rate_axes", ())

    def start_rate(self, rates: Mapping[str, float]) -> Any:
        return self._command("rate_start", {"rates": dict(rates)}, lambda: self.driver.start_rate(rates))

    def rate(self) -> dict[str, float]:
        return self._read("rate", "the rates", self.driver.rate)

    def stop_rate(self, axes: list[str]) -> Any:
        return self._command("rate_stop", {"axes": list(axes)}, lambda: self.driver.stop_rate(axes))


class ReplayedLight(_Replayed):
    def __init__(self, driver: Any, tape: Any, finished: Callable[[], bool] = lambda: True):
        super().__init__(driver, tape, finished)
        self._pending: dict[str, Any] = {}

    def set_on(self, on: bool) -> None:
        self._pending["on"] = on
        self.driver.set_on(on)

    def set_level(self, level: float) -> None:
        self._pending["level"] = level
        self.driver.set_level(level)

    def state(self) -> LightState:
        fault = self.tape.fault("set")
        if fault is not None:
            return self._faults("set", fault, self.driver.state)
        ex = self.tape.expect("set", self._pending)
        self._pending = {}
        st = self.driver.state()
        self._same("the lamp state", ex.response, {"on": st.on, "level": st.level})
        return st


class ReplayedSensor(_Replayed):
    def describe(self) -> list:
        return self.driver.describe()

    def capture(self, n_frames: int) -> list:
        fault = self.tape.fault("capture")
        if fault is not None:
            return self._faults("capture", fault, lambda: self.driver.capture(n_frames))
        ex = self.tape.expect("capture", {"frames": n_frames})
        readings = self.driver.capture(n_frames)
        channels = self.driver.describe()

        def encoded(rs: list) -> bytes:  # the logged form: same channels, values, times and counters
            return encode_capture(channels, [conform(r, channels, self.tape.device) for r in rs], {})

        if encoded(readings) != encoded(ex.response):
            self._same("the readings", _plain(ex.response), _plain(readings))
            raise divergence(self.tape, "the driver parsed the readings differently from the recorded bytes (their blocks differ)")
        return readings


def _plain(readings: list) -> list[dict[str, Any]]:
    """Readings as JSON-like values, to name what differs."""
    return [{"t_s": r.t_s.tolist(), "counter": None if r.counter is None else r.counter.tolist(),
             "values": {k: v.tolist() if hasattr(v, "tolist") else [a.tolist() for a in v] for k, v in r.values.items()}}
            for r in readings]


class ChunkPort:
    """A port handing out the recorded ``rx`` chunks one per read (a byte stream's replay); what the driver
    writes must be the recorded ``tx``, in order. Past the last chunk, while the driver is to raise the run's
    fault again (``tape.faulting``), a read times out (the run's reads found nothing more)."""

    timeout = 0.0
    in_waiting = 0

    def __init__(self, tape: Any):
        self.tape = tape
        self.chunks = [data for direction, data in tape.transport if direction == "rx"]
        self.sent = [data for direction, data in tape.transport if direction == "tx"]
        self.pos = 0

    @property
    def done(self) -> bool:
        return self.pos == len(self.chunks)

    def read(self, size: int = 1) -> bytes:
        if self.done:
            if self.tape.faulting is not None:  # the run's driver read nothing more before it gave up: a timeout
                return b""
            raise divergence(self.tape, "the driver reads more bytes than the recording holds")
        self.pos += 1
        return self.chunks[self.pos - 1]

    def write(self, data: bytes) -> int:
        if not self.sent or self.sent[0] != data:
            expected = f"{self.sent[0]!r}" if self.sent else "nothing more"
            raise divergence(self.tape, f"the driver wrote {data!r} to the stream, the recording {expected}")
        self.sent.pop(0)
        return len(data)

    def reset_input_buffer(self) -> None: ...

    def close(self) -> None: ...


def replayed_stream(make: Callable[[dict[str, Any]], Any], settings: Mapping[str, Any], tape: Any,
                    **extra: Any) -> ReplayedSensor:
    """A frame-stream sensor (:mod:`.frame_stream`) replayed: its driver, built by ``make(settings)`` as the run's
    was (numbering requests when the run's driver made them: with its own emulator, never over UDP; ``extra``
    settings the driver derived from its emulator), reads the recorded stream one recorded read at a time."""
    sync = settings.get("sync", "emulator" in settings) and not settings.get("udp")
    driver = make({**{k: v for k, v in offline(settings).items() if k != "udp"}, "url": "replay", "sync": sync, **extra})
    port = ChunkPort(tape)
    driver.stream.use_port(port)
    return ReplayedSensor(driver, tape, lambda: port.done)


def replayed_line(make: Callable[[dict[str, Any], Any], Any], wrap: Callable[[Any, Any, Callable[[], bool]], _Replayed],
                  settings: Mapping[str, Any], ctx: Any, tape: Any) -> _Replayed:
    """A line-protocol device replayed: its driver, ``make(settings, transport)``, on :func:`scripted_line`'s
    transport, wrapped in ``wrap`` (:class:`ReplayedStage`, :class:`ReplayedLight`); it is finished when the
    recorded replies are all read."""
    io, port = scripted_line(settings, ctx, tape)
    return wrap(make(offline(settings), io), tape, lambda: port.done)


def scripted_line(settings: Mapping[str, Any], ctx: Any, tape: Any) -> tuple[Any, Any]:
    """A LineTransport answering each recorded command with its recorded reply; returns (transport, port)."""
    from .scripted import ScriptedPort, dialogue_from_records
    from .serial_line import LineTransport

    timeout_s = settings.get("timeout_s", 0.5)
    # an answer that came after a recorded read timeout arrives again mid-way through the driver's wait
    # for it after its own timeout (LineTransport drains for one more timeout)
    port = ScriptedPort(dialogue_from_records(tape.transport, tape.timeouts), mismatch=lambda what: divergence(tape, what),
                        late_after_s=1.5 * timeout_s)
    io = LineTransport("replay", ctx, timeout_s=timeout_s, retries=settings.get("retries", 2), opener=lambda: port)
    return io, port
