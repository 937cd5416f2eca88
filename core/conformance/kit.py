"""The turntable conformance tests (pytest). See the package docstring for how a plugin runs them.

Expected outcomes: a transient fault (no reply, late reply, corrupt frame, dropped connection) that hits
one request is retried — the operation succeeds and a ``retry`` or ``reconnect`` event is recorded; a
persistent fault (no reply until cleared, a protocol error, a stuck axis, an interlock trip) raises a
:class:`~metrostand.status.DeviceError` whose message names the device, and the stage works again once
the fault is cleared. A stage with a rate mode (:class:`~metrostand.devices.RateStage`) also runs the rate
tests: each axis reads back its commanded rate within ``Rig.rate_accuracy_deg_s`` (the emulator's stated
accuracy), a rate above the limit is refused before anything moves, ``stop()`` stops spinning axes.
Angles in degrees, rates in deg/s.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import pytest

from ..clock import WallClock
from ..devices import Identity, RateStage, RotaryStage
from ..hooks import DeviceContext
from ..status import DeviceError
from ..transport.emulation import FAULT_KINDS


class FaultInjector(Protocol):
    def inject(self, kind: str, count: int | None = 1, after: int = 0, **params: Any) -> None: ...

    def clear(self, kind: str | None = None) -> None: ...


@dataclass
class Rig:
    """A stage under test, the fault injector of its emulator and the events its context recorded."""

    stage: RotaryStage
    faults: FaultInjector
    events: list[tuple[str, dict[str, Any]]]
    reply_timeout_s: float = 0.2  # the driver's read timeout (late replies are injected past it)
    supports: frozenset[str] = frozenset(FAULT_KINDS)
    move_timeout_s: float = 20.0
    rate_accuracy_deg_s: float = 0.0  # the emulator's stated accuracy of a rate read back at constant rate
    extra: dict[str, Any] = field(default_factory=dict)


def recording_context(name: str = "turntable", **kw: Any) -> tuple[DeviceContext, list[tuple[str, dict[str, Any]]]]:
    """A DeviceContext that keeps the driver's events (and raw bytes in ``ctx.raw``) in lists."""
    events: list[tuple[str, dict[str, Any]]] = []
    raw: list[tuple[str, bytes]] = []
    ctx = DeviceContext(name, WallClock(), {}, Path("."), record_bytes=lambda d, b: raw.append((d, bytes(b))),
                        record_event=lambda k, f: events.append((k, dict(f))), **kw)
    ctx.raw = raw  # type: ignore[attr-defined]
    return ctx, events


def _within(lim_min: float, lim_max: float, want: float) -> float:
    return min(max(want, lim_min), lim_max)


def _longest_move(rig: Rig) -> tuple[str, float, float]:
    """The axis, its position and the far end of its limits with the longest move in time (deg): a 90° move at
    20 deg/s on an emulator 20 times faster than wall time is over in 0.25 s, so short moves can end before a
    query made during them is answered."""
    here = rig.stage.position()

    def far_end(a: str) -> float:
        lim = rig.stage.limits[a]
        return lim.max_deg if lim.max_deg - here[a] >= here[a] - lim.min_deg else lim.min_deg

    axis = max(rig.stage.axes, key=lambda a: abs(far_end(a) - here[a]) / rig.stage.limits[a].max_rate_deg_s)
    return axis, here[axis], far_end(axis)


class TurntableConformance:
    """Subclass (as ``Test...``) and provide a ``rig`` fixture yielding a :class:`Rig`."""

    tolerance_deg = 1e-3

    # -- helpers ---------------------------------------------------------------------------------
    @staticmethod
    def _targets(rig: Rig, scale: float = 1.0) -> dict[str, float]:
        out = {}
        for i, axis in enumerate(rig.stage.axes):
            lim = rig.stage.limits[axis]
            out[axis] = _within(lim.min_deg, lim.max_deg, scale * (2.0 + 1.5 * i))
        return out

    def _move(self, rig: Rig, targets: dict[str, float]) -> None:
        rig.stage.move_to(targets).wait(rig.move_timeout_s)

    def _assert_at(self, rig: Rig, targets: dict[str, float], after: str = "the move ended") -> None:
        pos = rig.stage.position()
        for axis, t in targets.items():
            assert abs(pos[axis] - t) <= self.tolerance_deg, \
                f"{after}, but position() reports axis {axis} at {pos[axis]} deg, commanded {t} deg (tolerance {self.tolerance_deg})"

    @staticmethod
    def _raises(what: str, call: Any, match: str) -> DeviceError:
        """``call()`` must raise a DeviceError whose message contains ``match`` (``what``: the situation, for the
        failure message)."""
        try:
            call()
        except DeviceError as exc:
            assert match in str(exc), f"{what}: the DeviceError must name {match!r}, it says {str(exc)!r}"
            return exc
        pytest.fail(f"{what}: the driver returned; it must raise metrostand.status.DeviceError naming {match!r}")

    def _need(self, rig: Rig, kind: str) -> None:
        if kind not in rig.supports:
            pytest.skip(f"this emulator cannot inject {kind!r}")

    def _recovered(self, rig: Rig, scale: float) -> None:
        targets = self._targets(rig, scale)
        self._move(rig, targets)
        self._assert_at(rig, targets)

    def _kinds(self, rig: Rig) -> list[str]:
        return [k for k, _ in rig.events]

    # -- identity, limits, motion ----------------------------------------------------------------
    def test_identify(self, rig: Rig) -> None:
        ident = rig.stage.identify()
        assert isinstance(ident, Identity), f"identify() returned {ident!r}, not a metrostand.devices.Identity"
        assert ident.vendor and ident.model, f"identify() names no vendor or no model: {ident}"

    def test_limits_reject_before_motion(self, rig: Rig) -> None:
        assert set(rig.stage.limits) >= set(rig.stage.axes), \
            f"limits has axes {sorted(rig.stage.limits)}, not each of the stage's axes {list(rig.stage.axes)}"
        axis = rig.stage.axes[0]
        before = rig.stage.position()
        beyond = rig.stage.limits[axis].max_deg + 1.0
        self._raises(f"move_to({{{axis!r}: {beyond}}}) beyond the soft limit", lambda: rig.stage.move_to({axis: beyond}), axis)
        assert rig.stage.position() == pytest.approx(before, abs=self.tolerance_deg), \
            f"a move refused as beyond the limits moved the stage: {before} before, {rig.stage.position()} after"
        self._raises("move_to() of an unknown axis", lambda: rig.stage.move_to({"no_such_axis": 0.0}), "no_such_axis")

    def test_move_and_query(self, rig: Rig) -> None:
        targets = self._targets(rig)
        status = rig.stage.move_to(targets)
        status.wait(rig.move_timeout_s)
        assert status.success, f"the status of move_to({targets}) returned from wait() without success"
        self._assert_at(rig, targets)
        assert rig.stage.on_target(), f"on_target() is False after the move to {targets} ended there"

    def test_on_target_only_when_there(self, rig: Rig) -> None:
        # the longest move, so that the on-target query (one exchange, a few tenths of a second on a loaded
        # host over an RTU pty) lands while the axis still moves
        axis, _, far = _longest_move(rig)
        status = rig.stage.move_to({axis: far})
        assert not rig.stage.on_target(), f"on_target() is True right after move_to({{{axis!r}: {far}}}), while the axis moves"
        status.wait(rig.move_timeout_s)
        assert rig.stage.on_target(), f"on_target() is False after the move to {axis} {far} deg ended"

    def test_stop_mid_move(self, rig: Rig) -> None:
        # the stop (a position query, then the stop command) must arrive while the move is under way, also
        # when a loaded host holds the exchange for a few tenths of a second
        axis, start, far = _longest_move(rig)
        rig.stage.move_to({axis: far})
        deadline = time.monotonic() + rig.move_timeout_s
        while abs(rig.stage.position()[axis] - start) < 0.1 and time.monotonic() < deadline:
            time.sleep(0.005)
        rig.stage.stop()
        time.sleep(0.05)
        a = rig.stage.position()[axis]
        time.sleep(0.05)
        b = rig.stage.position()[axis]
        assert abs(a - b) <= self.tolerance_deg, "axis still moving after stop()"
        assert abs(b - far) > 1.0, "stop() did not stop the move"
        rig.stage.stop()  # stopping a stage at rest must not raise

    # -- transient faults: retried, nothing lost -------------------------------------------------
    @pytest.mark.parametrize("kind", ["no_reply", "delayed_reply", "corrupt", "drop_connection"])
    def test_transient_fault_is_retried(self, rig: Rig, kind: str) -> None:
        self._need(rig, kind)
        rig.events.clear()
        params = {"delay_s": 1.5 * rig.reply_timeout_s} if kind == "delayed_reply" else {}
        rig.faults.inject(kind, 1, **params)
        targets = self._targets(rig, 0.5)
        try:
            self._move(rig, targets)
        except DeviceError as exc:
            pytest.fail(f"one {kind} fault made the move raise ({exc}): a transient fault is retried (the settings' "
                        "retries >= 1) and the move goes on")
        self._assert_at(rig, targets, f"a move with one {kind} fault ended")
        assert {"retry", "reconnect"} & set(self._kinds(rig)), \
            f"{kind}: no retry or reconnect was logged (events: {self._kinds(rig)}); log each through ctx.record_event " \
            "(LineTransport and with_retries do)"
        self._recovered(rig, 1.0)

    # -- persistent faults: clear error, stage usable once cleared -------------------------------
    def test_persistent_no_reply_raises(self, rig: Rig) -> None:
        self._need(rig, "no_reply")
        rig.faults.inject("no_reply", None)
        self._raises("position() while the controller answers nothing", rig.stage.position, rig.stage.name)
        assert "retry" in self._kinds(rig), \
            f"the driver gave up on a silent controller without retrying (events: {self._kinds(rig)}): a missing reply " \
            "is transient, retry it at least once (LineTransport's retries, the settings' retries >= 1) and log each retry"
        rig.faults.clear()
        self._recovered(rig, 0.5)

    def test_protocol_error_raises(self, rig: Rig) -> None:
        self._need(rig, "protocol_error")
        rig.faults.inject("protocol_error", 1)
        self._raises("a move the controller refuses (protocol error)", lambda: self._move(rig, self._targets(rig, 0.5)),
                     rig.stage.name)
        rig.faults.clear()
        self._recovered(rig, 1.0)

    def test_stuck_axis_raises(self, rig: Rig) -> None:
        self._need(rig, "stuck_axis")
        axis = rig.stage.axes[-1]
        rig.faults.inject("stuck_axis", axis=axis)
        self._raises(f"a move of axis {axis}, stuck", lambda: self._move(rig, {axis: self._targets(rig, 2.0)[axis]}), axis)
        rig.stage.stop()
        rig.faults.clear()
        self._recovered(rig, 1.0)

    def test_interlock_trip_raises(self, rig: Rig) -> None:
        self._need(rig, "interlock")
        axis = rig.stage.axes[0]
        status = rig.stage.move_to({axis: _within(rig.stage.limits[axis].min_deg, rig.stage.limits[axis].max_deg, 60.0)})
        rig.faults.inject("interlock")
        self._raises("a move's wait when the interlock opens during it", lambda: status.wait(rig.move_timeout_s), "interlock")
        self._raises("a move with the interlock open", lambda: self._move(rig, self._targets(rig)), "interlock")
        rig.stage.stop()
        rig.faults.clear()
        self._recovered(rig, 1.0)

    # -- rate mode (RateStage) -------------------------------------------------------------------
    @staticmethod
    def _rate_stage(rig: Rig) -> RateStage:
        if not isinstance(rig.stage, RateStage) or not rig.stage.rate_axes:
            pytest.skip("this stage has no rate mode (metrostand.devices.RateStage)")
        return rig.stage

    def _until_at_rest(self, rig: Rig, stage: RateStage) -> dict[str, float]:
        deadline = time.monotonic() + rig.move_timeout_s
        rates = stage.rate()
        while any(abs(r) > rig.rate_accuracy_deg_s for r in rates.values()) and time.monotonic() < deadline:
            time.sleep(0.01)
            rates = stage.rate()
        return rates

    def test_rate_accuracy(self, rig: Rig) -> None:
        stage = self._rate_stage(rig)
        for i, axis in enumerate(stage.rate_axes):
            want = (-1.0) ** i * 0.25 * stage.limits[axis].max_rate_deg_s
            stage.start_rate({axis: want}).wait(rig.move_timeout_s)
            for _ in range(5):
                got = stage.rate()
                assert abs(got[axis] - want) <= rig.rate_accuracy_deg_s, f"axis {axis} at {got[axis]} deg/s, commanded {want}"
                assert all(abs(v) <= rig.rate_accuracy_deg_s for a, v in got.items() if a != axis), f"other axes move: {got}"
            stage.stop_rate([axis]).wait(rig.move_timeout_s)
            assert abs(stage.rate()[axis]) <= rig.rate_accuracy_deg_s, \
                f"axis {axis} at {stage.rate()[axis]} deg/s after stop_rate([{axis!r}]) ended"

    def test_rate_above_limit_is_refused_before_motion(self, rig: Rig) -> None:
        stage = self._rate_stage(rig)
        axis = stage.rate_axes[0]
        before = stage.position()
        too_fast = 1.5 * stage.limits[axis].max_rate_deg_s
        self._raises(f"start_rate({{{axis!r}: {too_fast}}}) above max_rate_deg_s", lambda: stage.start_rate({axis: too_fast}), axis)
        assert all(abs(v) <= rig.rate_accuracy_deg_s for v in stage.rate().values()), \
            f"a rate refused as above the limit set axes turning: {stage.rate()}"
        assert stage.position() == pytest.approx(before, abs=self.tolerance_deg), \
            f"a rate refused as above the limit moved the stage: {before} before, {stage.position()} after"

    def test_stop_stops_spinning_axes(self, rig: Rig) -> None:
        stage = self._rate_stage(rig)
        stage.start_rate({a: 0.2 * stage.limits[a].max_rate_deg_s for a in stage.rate_axes}).wait(rig.move_timeout_s)
        stage.stop()  # what the engine's teardown calls
        rates = self._until_at_rest(rig, stage)
        assert all(abs(v) <= rig.rate_accuracy_deg_s for v in rates.values()), f"still spinning after stop(): {rates}"
        a = stage.position()
        time.sleep(0.05)
        assert stage.position() == pytest.approx(a, abs=self.tolerance_deg), f"still moving after stop(): {a}, then {stage.position()}"
        stage.stop()  # stopping a stage at rest must not raise
