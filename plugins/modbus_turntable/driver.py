"""Driver of a Modbus turntable (TCP, RTU, RTU over TCP) through pymodbus' sync clients.

Targets are written as one ``write_registers`` request (both 16-bit halves of the 32-bit value);
stale input is flushed before each Modbus TCP request; reads time out after ``timeout_s``; no reply, a corrupted frame and a lost connection (pymodbus' ConnectionException
or the operating system's: reset, refused, broken pipe, a serial line gone) are retried ``retries`` times (logged),
the connection re-opened when lost (also when the controller closed it between requests); with RTU framing a retry waits out a late
reply first; a Modbus exception response is the
device refusing and raises a :class:`DeviceError` with the exception code at once. Axes whose map has a
``rate`` block run rate segments: the demanded rate written as one ``write_registers`` request, then the
command register's rate value; the actual rate read from its two registers; stopped like a move.
"""
from __future__ import annotations

import logging
import socket
import time
from typing import Any, Callable, Mapping

from metrostand.devices import Identity
from metrostand.hooks import DeviceContext
from metrostand.status import DeviceError
from metrostand.transport.retry import Transient, with_retries
from metrostand.transport.serial_line import waiting
from metrostand.transport.stage import AxisReading, PolledRateStage, Refused, beyond_limit, limits_from_settings

from .regmap import EXAMPLE_MAP, parse_map

ILLEGAL_DATA_VALUE = 3  # the answer of a controller to a target out of its range (Modbus has no way to tell the range)
EXCEPTIONS = {1: "illegal function", 2: "illegal data address", 3: "illegal data value", 4: "device failure",
              5: "acknowledge", 6: "device busy", 10: "gateway path unavailable", 11: "gateway target failed to respond"}


def make_client(settings: Mapping[str, Any], trace: Callable[[bool, bytes], bytes]) -> Any:
    from pymodbus import FramerType
    from pymodbus.client import ModbusSerialClient, ModbusTcpClient

    logging.getLogger("pymodbus").setLevel(logging.CRITICAL)  # the driver reports through the run log
    kind = settings.get("transport", "tcp")
    timeout = float(settings.get("timeout_s", 0.5))
    if kind == "rtu":
        return ModbusSerialClient(settings["serial_port"], framer=FramerType.RTU, baudrate=settings.get("baudrate", 115200),
                                  timeout=timeout, retries=0, trace_packet=trace)
    framer = FramerType.RTU if kind == "rtu_over_tcp" else FramerType.SOCKET
    return ModbusTcpClient(settings["host"], port=int(settings.get("port", 502)), framer=framer, timeout=timeout,
                           retries=0, reconnect_delay=0, trace_packet=trace)


FUNCTION = {"read_holding_registers": 3, "read_input_registers": 4, "write_coil": 5, "write_register": 6,
            "write_registers": 16, "read_device_information": 0x2B}


def not_the_answer(result: Any, method: str, args: tuple, kw: dict) -> str:
    """Why an RTU reply ``result`` cannot answer the request ``method(*args, **kw)`` of the pymodbus client (another
    function code, register count or address), or "".

    RTU replies carry no transaction id: a reply later than the driver waited for comes back as the answer
    of the next request. What the reply tells is checked; two reads of the same length stay indistinguishable."""
    want = FUNCTION.get(method)
    if want is not None and result.function_code != want:
        return f"function code {result.function_code}, asked {want}"
    if method.startswith("read_") and "count" in kw and len(result.registers) != kw["count"]:
        return f"{len(result.registers)} registers, asked {kw['count']}"
    if method.startswith("write_") and result.address != args[0]:
        return f"address {result.address}, asked {args[0]}"
    return ""


class ModbusTurntable(PolledRateStage):
    """``client``: a ready pymodbus sync client; else ``connect(settings, trace)`` builds one (replay: a scripted one)."""

    def __init__(self, settings: Mapping[str, Any], ctx: DeviceContext, client: Any = None,
                 connect: Callable[[Mapping[str, Any], Callable[[bool, bytes], bytes]], Any] = make_client):
        self.map = parse_map(settings.get("register_map", EXAMPLE_MAP))
        super().__init__(ctx.name, tuple(self.map.axes), limits_from_settings(settings, tuple(self.map.axes)),
                         tolerance_deg=settings.get("tolerance_deg", 1e-3), poll_s=settings.get("poll_s", 0.01),
                         stall_s=settings.get("stall_s", 1.0), clock=ctx.clock,
                         rate_tolerance_deg_s=settings.get("rate_tolerance_deg_s", 0.01),
                         rate_axes=[a for a, m in self.map.axes.items() if m.rate_target is not None])
        self.ctx = ctx
        self.retries = int(settings.get("retries", 2))
        kind = settings.get("transport", "tcp")
        self.rtu = kind != "tcp"
        self.where = f"{kind} {settings.get('serial_port')}" if kind == "rtu" else f"{kind} {settings.get('host')}:{settings.get('port', '')}"
        self.client = client or connect(settings, self._trace)

    def _trace(self, sending: bool, packet: bytes) -> bytes:
        self.ctx.record_bytes("tx" if sending else "rx", packet)
        return packet

    def _call(self, what: str, method: str, *args: Any, **kw: Any) -> Any:
        """One Modbus request with bounded retries; an exception response raises DeviceError."""
        from pymodbus.exceptions import ConnectionException, ModbusIOException

        def attempt() -> Any:
            if not self.rtu:
                self._flush()
            if not self.client.connected and not self.client.connect():
                self.ctx.record_event("reconnect", {"device": self.name, "where": self.where})
                raise Transient("cannot connect")
            try:
                result = getattr(self.client, method)(*args, device_id=self.map.device_id, **kw)
            except (ConnectionException, OSError) as exc:  # pymodbus' own, or the OS's: reset, broken pipe, a serial line gone
                self._lost()
                raise Transient(f"connection lost ({type(exc).__name__}: {exc})") from None
            except ModbusIOException as exc:
                if self.rtu:
                    self._outwait_late_reply()
                raise Transient(f"no valid reply ({exc})") from None
            if result.isError():
                code = getattr(result, "exception_code", None)
                raise Refused(self.name, f"{what}: Modbus exception {code} ({EXCEPTIONS.get(code, 'unknown')})", code)
            if self.rtu and (why := not_the_answer(result, method, args, kw)):
                self._outwait_late_reply()
                raise Transient(f"a late reply to an earlier request ({why})")
            return result

        return with_retries(self.ctx, what, self.retries, attempt, self.where)

    def _lost(self) -> None:
        """Close the connection; the next attempt opens it again (a power-cycled controller answers a new one)."""
        self.client.close()
        self.ctx.record_event("reconnect", {"device": self.name, "where": self.where})

    def _outwait_late_reply(self) -> None:
        """RTU framing, after no valid reply: wait one more reply timeout, then discard what came meanwhile.

        An RTU reply carries no transaction id: the late answer to the abandoned request, arriving while
        the retry or the next request waits, passed for its answer (another axis' position). Flushing
        before each request did not help: the late answer comes after the retry went out."""
        time.sleep(self.client.comm_params.timeout_connect)
        self._flush()

    def _flush(self) -> None:
        """Discard stale input (a late response to an earlier request), recording it; a connection the
        controller closed or reset meanwhile is closed here, so that the request goes out on a new one."""
        port = getattr(self.client, "socket", None)
        data = b""
        try:
            if isinstance(port, socket.socket):
                while chunk := port.recv(4096, socket.MSG_DONTWAIT):
                    data += chunk
                self._lost()  # recv returned b"": the peer closed the connection
            elif hasattr(port, "in_waiting"):  # a pyserial port
                data = port.read(waiting(port))
        except (BlockingIOError, InterruptedError):
            pass
        except OSError:
            self._lost()
        if data:
            self.ctx.record_bytes("rx", data)

    # -- primitives ------------------------------------------------------------------------------
    def identify(self) -> Identity:
        info = {k: v.decode("ascii", "replace") if isinstance(v, bytes) else str(v)
                for k, v in self._call("read device identification", "read_device_information", read_code=3).information.items()}
        return Identity(info.get(0, ""), info.get(5, "") or info.get(1, ""), info.get(6, ""), info.get(2, ""))

    def _start(self, axis: str, target_deg: float) -> None:
        a = self.map.axes[axis]
        try:
            self._call(f"write target of {axis}", "write_registers", a.target, self.map.to_registers(round(target_deg * a.target_scale)))
            if a.command is not None:
                self._call(f"start {axis}", "write_register", a.command, a.start_value)
            else:
                self._call(f"start {axis}", "write_coil", a.start_coil, True)
        except Refused as exc:  # illegal data value for a target or its start: out of the controller's range
            if exc.code != ILLEGAL_DATA_VALUE:
                raise
            raise beyond_limit(self.name, axis, target_deg, None, str(exc).removeprefix(f"{self.name}: ")) from None

    def _halt(self, axis: str) -> None:
        a = self.map.axes[axis]
        if a.command is not None:
            self._call(f"stop {axis}", "write_register", a.command, a.stop_value)
        else:
            self._call(f"stop {axis}", "write_coil", a.stop_coil, True)

    def _start_rate(self, axis: str, rate_deg_s: float) -> None:
        a = self.map.axes[axis]
        self._call(f"write rate of {axis}", "write_registers", a.rate_target, self.map.to_registers(round(rate_deg_s * a.rate_target_scale)))
        self._call(f"start rate of {axis}", "write_register", a.command, a.rate_value)

    def _read_rate(self, axis: str) -> float:
        a = self.map.axes[axis]
        return self.map.from_registers(self._read_regs(f"read rate of {axis}", a.rate_actual_table, a.rate_actual, 2)) / a.rate_actual_scale

    def _read_regs(self, what: str, table: str, address: int, count: int) -> list[int]:
        method = "read_input_registers" if table == "input" else "read_holding_registers"
        regs = self._call(what, method, address, count=count).registers
        if len(regs) != count:
            raise DeviceError(self.name, f"{what}: {len(regs)} registers in the reply, {count} asked for")
        return regs

    def _read(self, axis: str) -> AxisReading:
        a = self.map.axes[axis]
        if a.actual_table == a.status_table and a.status == a.actual + 2:  # one request for both
            regs = self._read_regs(f"read {axis}", a.actual_table, a.actual, 3)
            pos_regs, status = regs[:2], regs[2]
        else:
            pos_regs = self._read_regs(f"read position of {axis}", a.actual_table, a.actual, 2)
            status = self._read_regs(f"read status of {axis}", a.status_table, a.status, 1)[0]
        fault = None
        if status >> a.fault_bit & 1:
            fault = "interlock open" if a.interlock_bit is not None and status >> a.interlock_bit & 1 else "drive fault"
        in_pos = bool(status >> a.in_position_bit & 1)
        moving = bool(status >> a.moving_bit & 1)
        return AxisReading(self.map.from_registers(pos_regs) / a.actual_scale, moving, in_pos and not moving, fault)

    def close(self) -> None:
        self.client.close()
