"""Driver of a CANopen CiA 402 turntable: one drive node per axis, profile position mode, SDO access.

Configuration (mode, profile velocity and acceleration, software limits) and commands go by SDO; the
controlword/statusword state machine is walked to operation enabled; a move is a target write plus a
rising new-set-point bit; target reached is statusword bit 10. EMCY messages are consumed as faults
(logged, and the axis then reports the fault); a boot-up message (the drive reset its communication)
is a lost connection: the drive is configured and enabled again before the next request. SDO aborts
raise :class:`DeviceError` at once (a target out of the drive's range names its limits 0x607D); SDO timeouts,
malformed responses and errors of the bus interface are retried. Rate segments use
profile velocity mode (modes of operation 3): target velocity 0x60FF (counts/s) with the halt bit clear
starts the axis on a ramp at the profile acceleration; the actual rate is velocity actual 0x606C; halt
(0x10F) ramps it down. A position move after it switches the drive back to profile position mode.
"""
from __future__ import annotations

import struct
from collections import deque
from typing import Any, Callable, Mapping, TypeVar

from metrostand.devices import Identity
from metrostand.hooks import DeviceContext
from metrostand.status import DeviceError
from metrostand.transport.retry import Transient, with_retries
from metrostand.transport.stage import AxisReading, PolledRateStage, Refused, beyond_limit, limits_from_settings

from . import od as o

T = TypeVar("T")


class Relay:
    """Raw frames and events from python-can's receive thread, handed to the run log from the caller's thread.

    The run log is not thread safe: the bus thread only queues (``rx`` frames as ``can_id`` 4 bytes
    big-endian + data, EMCY and boot-up events); :meth:`flush` records them in arrival order.
    """

    def __init__(self, ctx: DeviceContext):
        self.ctx = ctx
        self._queue: deque[tuple[str, Any, Any]] = deque()

    def __call__(self, msg: Any) -> None:  # a python-can listener (a callable is one)
        self._queue.append(("rx", struct.pack(">I", msg.arbitration_id) + bytes(msg.data), None))

    def event(self, kind: str, fields: dict[str, Any]) -> None:
        self._queue.append(("event", kind, fields))

    def flush(self) -> None:
        while self._queue:
            what, a, b = self._queue.popleft()
            if what == "rx":
                self.ctx.record_bytes("rx", a)
            else:
                self.ctx.record_event(a, b)


class CanopenTurntable(PolledRateStage):
    """``network``: an already set-up ``canopen.Network`` (replay plays recorded frames through one)."""

    def __init__(self, settings: Mapping[str, Any], ctx: DeviceContext, network: Any = None):
        import canopen

        self.node_ids = dict(settings.get("nodes", {"outer": 1, "middle": 2, "inner": 3}))
        axes = tuple(self.node_ids)
        super().__init__(ctx.name, axes, limits_from_settings(settings, axes), tolerance_deg=settings.get("tolerance_deg", 1e-3),
                         poll_s=settings.get("poll_s", 0.01), stall_s=settings.get("stall_s", 1.0), clock=ctx.clock,
                         rate_tolerance_deg_s=settings.get("rate_tolerance_deg_s", 0.01))
        self.ctx = ctx
        self._velocity_mode: set[str] = set()  # axes switched to profile velocity mode
        self.retries = int(settings.get("retries", 2))
        self.cpd = int(settings.get("counts_per_deg", 100000))
        self.where = f"CAN {settings.get('interface', 'virtual')}:{settings.get('channel', '')}"
        self.relay = Relay(ctx)
        self.network = canopen.Network() if network is None else network
        self.network.NOTIFIER_CYCLE = 0.05  # prompt shutdown
        # first: python-can's notifier calls the listeners one after the other, and the SDO client wakes on the
        # network's own; after it, a response could reach the relay after the driver had recorded its next request
        # (a loaded host preempting the notifier between the two), and the run log would file it under that request
        self.network.listeners.insert(0, self.relay)
        send = self.network.send_message

        def send_recorded(can_id: int, data: bytes, remote: bool = False) -> None:
            self.relay.flush()
            ctx.record_bytes("tx", struct.pack(">I", can_id) + bytes(data))
            send(can_id, data, remote)

        self.network.send_message = send_recorded
        if network is None:
            self.network.connect(interface=settings.get("interface", "virtual"), channel=settings["channel"],
                                 **({"bitrate": settings["bitrate"]} if "bitrate" in settings else {}))
        self.nodes: dict[str, Any] = {}
        self.emcy: dict[str, str] = {}
        self._configured: set[str] = set()
        self._rebooted: set[str] = set()  # axes whose drive reset its communication since the last read
        for axis, node_id in self.node_ids.items():
            node = self.network.add_node(node_id, o.build_od(self.cpd))
            node.sdo.RESPONSE_TIMEOUT = float(settings.get("timeout_s", 0.3))
            node.sdo.MAX_RETRIES = 1  # retries are ours, logged
            node.emcy.add_callback(lambda err, a=axis: self._on_emcy(a, err))
            self.network.subscribe(0x700 + node_id, lambda cid, data, ts, a=axis: self._on_nmt(a, data))
            self.nodes[axis] = node

    # -- bus events ------------------------------------------------------------------------------
    def _on_emcy(self, axis: str, err: Any) -> None:
        text = o.EMCY_TEXT.get(err.code, err.get_desc() or "device specific")
        self.relay.event("emcy", {"device": self.name, "axis": axis, "code": f"0x{err.code:04X}", "text": text})
        if err.code:
            self.emcy[axis] = f"EMCY 0x{err.code:04X} ({text})"

    def _on_nmt(self, axis: str, data: bytes) -> None:
        if bytes(data[:1]) == b"\x00":  # boot-up: the drive forgot its configuration and state
            self._configured.discard(axis)
            self._rebooted.add(axis)
            self.relay.event("reconnect", {"device": self.name, "axis": axis, "where": self.where, "reason": "boot-up"})

    # -- SDO with retries ------------------------------------------------------------------------
    def _sdo(self, axis: str, what: str, fn: Callable[[Any], T], configure: bool = True) -> T:
        import can
        from canopen.sdo.exceptions import SdoAbortedError, SdoCommunicationError

        def attempt() -> T:
            if configure and axis not in self._configured:
                self._configure(axis)
            try:
                return fn(self.nodes[axis].sdo)
            except SdoCommunicationError as exc:
                raise Transient(f"SDO: {exc}") from None
            except (can.CanError, OSError) as exc:  # the bus interface's (a SocketCAN send failing, an adapter gone)
                raise Transient(f"CAN interface: {type(exc).__name__}: {exc}") from None
            except SdoAbortedError as exc:
                raise Refused(self.name, f"axis {axis}: {what}: SDO abort 0x{exc.code:08X} ({exc})", exc.code) from None
            finally:
                self.relay.flush()

        return with_retries(self.ctx, f"{what} ({axis}, node {self.node_ids[axis]})", self.retries, attempt, self.where)

    def _write(self, axis: str, index: int, value: int, sub: int | None = None) -> None:
        def fn(sdo: Any) -> None:
            var = sdo[index] if sub is None else sdo[index][sub]
            var.raw = value

        self._sdo(axis, f"write 0x{index:04X}", fn)

    def _get(self, axis: str, index: int, sub: int | None = None, configure: bool = True) -> Any:
        return self._sdo(axis, f"read 0x{index:04X}", lambda sdo: (sdo[index] if sub is None else sdo[index][sub]).raw, configure)

    def _configure(self, axis: str) -> None:
        """Profile position mode, profile velocity/acceleration and software limits from the stand's limits."""
        self._configured.add(axis)
        self._velocity_mode.discard(axis)
        lim = self.limits[axis]
        try:
            self._write(axis, 0x6060, o.PROFILE_POSITION)
            self._write(axis, 0x6081, round(lim.max_rate_deg_s * self.cpd))
            self._write(axis, 0x6083, round(lim.max_accel_deg_s2 * self.cpd))
            self._write(axis, 0x607D, round(lim.min_deg * self.cpd), 1)
            self._write(axis, 0x607D, round(lim.max_deg * self.cpd), 2)
        except BaseException:
            self._configured.discard(axis)
            raise

    def _enable(self, axis: str) -> int:
        sw = self._get(axis, 0x6041)
        if sw & o.SW_FAULT:
            self.ctx.record_event("fault_reset", {"device": self.name, "axis": axis, "fault": self._fault_text(axis)})
            self._write(axis, 0x6040, 0)
            self._write(axis, 0x6040, o.CW_FAULT_RESET)
            self.emcy.pop(axis, None)
            sw = self._get(axis, 0x6041)
            if sw & o.SW_FAULT:
                raise DeviceError(self.name, f"axis {axis}: drive fault persists after reset: {self._fault_text(axis)}")
        if not sw & o.SW_OP_ENABLED:
            for cw in (o.CW_SHUTDOWN, o.CW_SWITCH_ON, o.CW_ENABLE):
                self._write(axis, 0x6040, cw)
            sw = self._get(axis, 0x6041)
            if not sw & o.SW_OP_ENABLED:
                raise DeviceError(self.name, f"axis {axis}: drive not operation enabled (statusword 0x{sw:04X})")
        return sw

    def _fault_text(self, axis: str) -> str:
        if axis in self.emcy:
            return self.emcy[axis]
        code = self._get(axis, 0x603F)
        return f"error code 0x{code:04X} ({o.EMCY_TEXT.get(code, 'device specific')})"

    # -- primitives ------------------------------------------------------------------------------
    def identify(self) -> Identity:
        """From the first drive's identity objects (no configuration: that comes with the first command)."""
        a = self.axes[0]
        get = lambda index, sub=None: self._get(a, index, sub, configure=False)  # noqa: E731
        return Identity(f"CANopen vendor 0x{get(0x1018, 1):08X}", str(get(0x1008)), str(get(0x1018, 4)), str(get(0x100A)))

    def _start(self, axis: str, target_deg: float) -> None:
        self._enable(axis)
        if axis in self._velocity_mode:
            self._write(axis, 0x6060, o.PROFILE_POSITION)
            self._velocity_mode.discard(axis)
        try:
            self._write(axis, 0x607A, round(target_deg * self.cpd))
            self._write(axis, 0x6040, o.CW_ENABLE)
            self._write(axis, 0x6040, o.CW_ENABLE | o.CW_NEW_SETPOINT | o.CW_CHANGE_IMMEDIATELY)
        except Refused as exc:  # value range exceeded: the drive's software position limits (0x607D) say which
            if exc.code not in o.ABORTS_VALUE_RANGE:
                raise
            limit = (self._get(axis, 0x607D, 1) / self.cpd, self._get(axis, 0x607D, 2) / self.cpd)
            raise beyond_limit(self.name, axis, target_deg, limit, str(exc).removeprefix(f"{self.name}: ")) from None

    def _start_rate(self, axis: str, rate_deg_s: float) -> None:
        self._enable(axis)
        if axis not in self._velocity_mode:
            self._write(axis, 0x6060, o.PROFILE_VELOCITY)
            self._velocity_mode.add(axis)
        self._write(axis, 0x60FF, round(rate_deg_s * self.cpd))
        self._write(axis, 0x6040, o.CW_ENABLE)  # halt bit clear: run at the target velocity

    def _read_rate(self, axis: str) -> float:
        return self._get(axis, 0x606C) / self.cpd

    def _halt(self, axis: str) -> None:
        """Halt (sent whatever the drive's state: a faulted or disabled drive holds still anyway)."""
        self._write(axis, 0x6040, o.CW_ENABLE | o.CW_HALT)

    def _read(self, axis: str) -> AxisReading:
        if axis in self._rebooted:  # the drive forgot a move in progress: command it again
            self._rebooted.discard(axis)
            if axis in self._targets:
                self.relay.event("recommand", {"device": self.name, "axis": axis, "target_deg": self._targets[axis]})
                self._start(axis, self._targets[axis])
        sw = self._get(axis, 0x6041)
        pos = self._get(axis, 0x6064) / self.cpd
        moving = self._get(axis, 0x606C) != 0
        fault = f"drive fault: {self._fault_text(axis)}" if sw & o.SW_FAULT else None
        settled = bool(sw & o.SW_TARGET_REACHED) or not sw & o.SW_OP_ENABLED  # a disabled drive holds still
        return AxisReading(pos, moving, settled and not moving, fault)

    def close(self) -> None:
        if self.network is not None:
            self.network.disconnect()
            self.network = None
