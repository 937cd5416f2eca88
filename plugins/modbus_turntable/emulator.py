"""Emulated Modbus turntable: a real pymodbus server (TCP, RTU over TCP, or RTU on a serial port or its own pty pair).

The register map is the stand file's (:mod:`.regmap`); the axes move on AxisKinematics. Request faults
are applied in the datastore action (Modbus exception; RTU: delayed reply) and in the server's packet
trace (no reply, corrupted frame, dropped connection; TCP: delayed reply). On a serial port a dropped
connection is a lost answer: there is no connection, and the port stays open. pymodbus 3.16's datastore is ``SimDevice``/``SimData``.

Rate mode (axes with a ``rate`` block): the command register's rate value ramps the axis to the demanded
rate; the actual-rate registers hold the table's measured rate (true rate plus uniform noise within
±``rate_noise_deg_s``) rounded to the register's scale: stated accuracy ``rate_accuracy_deg_s`` =
±(``rate_noise_deg_s`` + 0.5 / scale) deg/s (the example map: scale 1000, ±(noise + 0.0005) deg/s). A rate
above the axis' ``max_rate_deg_s`` is refused with exception 3 (illegal data value).
"""
from __future__ import annotations

import asyncio
import threading
import time
from typing import Any, Mapping

from metrostand.devices import AxisLimits
from metrostand.transport.emulation import EmulatedTable, Hits, flip_byte, serve_until_interrupted
from metrostand.transport.line_server import parse_listen, probe_listen

from .regmap import EXAMPLE_MAP, RegisterMap, parse_map

FC_READ = {1: "coils", 3: "holding", 4: "input"}
FC_WRITE_HOLDING = {6, 16}
FC_WRITE_COILS = {5, 15}


class ModbusTurntableEmulator:
    def __init__(self, settings: Mapping[str, Any] | None = None):
        s = dict(settings or {})
        self.map: RegisterMap = parse_map(s.get("register_map", EXAMPLE_MAP))
        limits = {a: AxisLimits(**v) for a, v in s.get("limits", {}).items()}
        self.table = EmulatedTable(tuple(self.map.axes), speed=s.get("speed", 1.0), limits=limits,
                                   settle_s=s.get("settle_s", 0.2), schedule=s.get("faults", ()),
                                   rate_noise_deg_s=s.get("rate_noise_deg_s", 0.0))
        scales = [a.rate_actual_scale for a in self.map.axes.values() if a.rate_actual is not None]
        self.rate_accuracy_deg_s = self.table.rate_accuracy_deg_s + (0.5 / min(scales) if scales else 0.0)
        self.tolerance_deg = float(s.get("tolerance_deg", 1e-4))
        self.framer: str | None = s.get("framer")  # socket (Modbus TCP) | rtu; default: rtu on a serial line, else socket
        self.baudrate = int(s.get("baudrate", 115200))
        self.identity = s.get("identity", {"VendorName": "Metrostand-emu", "ProductCode": "MBT3", "ModelName": "Modbus three-axis table",
                                           "MajorMinorRevision": "1.0", "UserApplicationName": "MB0001"})
        self.targets = {a: 0.0 for a in self.map.axes}
        self.rate_targets = {a: 0.0 for a in self.map.axes}
        self._pending = Hits()  # the faults of the request being answered, for its packet trace
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self.server: Any = None
        self.serial_port: str | None = None  # set by start: RTU on this serial port
        self._line: Any = None  # the pty pair it made for ``listen: pty``

    # -- datastore -------------------------------------------------------------------------------
    def _device(self) -> Any:
        from pymodbus.simulator import DataType, SimData, SimDevice

        top = max(max(a.target, a.actual, a.status, a.command or 0, a.rate_target or 0, a.rate_actual or 0)
                  for a in self.map.axes.values()) + 2
        coil_top = max([0] + [max(a.start_coil, a.stop_coil) for a in self.map.axes.values() if a.start_coil is not None]) + 16
        regs = lambda n: [SimData(0, count=n, values=0, datatype=DataType.REGISTERS)]  # noqa: E731
        bits = lambda n: [SimData(0, count=n, values=False, datatype=DataType.BITS)]  # noqa: E731
        return SimDevice(self.map.device_id, simdata=(bits(coil_top), bits(16), regs(top), regs(top)), action=self._action)

    def _identity(self) -> Any:
        from pymodbus.pdu.device import ModbusDeviceIdentification

        return ModbusDeviceIdentification(info_name=self.identity)

    async def _action(self, fc: int, start: int, address: int, count: int, registers: list, values: list | None):
        from pymodbus.constants import ExcCodes

        if values is None and fc not in FC_READ:
            return None  # the read-back of a write: same request, no new faults
        hits = self.table.faults.take()
        self._pending.update(hits)
        if hits.delay_s is not None and self.framer == "rtu":  # RTU (no transaction ids): the late answer in order
            await asyncio.sleep(hits.delay_s)
        if "protocol_error" in hits:
            return ExcCodes.DEVICE_FAILURE
        if values is None:
            self._refresh(FC_READ[fc], start, registers)
            return None
        span = range(address, address + len(values or []))
        for name, a in self.map.axes.items():
            if fc in FC_WRITE_HOLDING:
                if a.target in span and a.target + 1 in span:
                    i = a.target - address
                    self.targets[name] = self.map.from_registers(list(values[i:i + 2])) / a.target_scale
                if a.rate_target is not None and a.rate_target in span and a.rate_target + 1 in span:
                    i = a.rate_target - address
                    self.rate_targets[name] = self.map.from_registers(list(values[i:i + 2])) / a.rate_target_scale
                if a.command is not None and a.command in span:
                    cmd = values[a.command - address]
                    refused = self._command(name, start=cmd == a.start_value, stop=cmd == a.stop_value,
                                            rate=a.rate_target is not None and cmd == a.rate_value)
                    if refused:
                        return refused
            elif fc in FC_WRITE_COILS and a.start_coil is not None:
                on = {c: v for c, v in zip(span, values)}
                refused = self._command(name, start=bool(on.get(a.start_coil)), stop=bool(on.get(a.stop_coil)))
                if refused:
                    return refused
        return None

    def _command(self, axis: str, start: bool, stop: bool, rate: bool = False):
        from pymodbus.constants import ExcCodes

        if stop:
            self.table.stop(axis)
        elif start or rate:
            why = self.table.spin(axis, self.rate_targets[axis]) if rate else self.table.move(axis, self.targets[axis])
            if why and "interlock" not in why:  # an open interlock shows in the status register instead
                return ExcCodes.ILLEGAL_VALUE
        return None

    def _refresh(self, table: str, start: int, registers: list) -> None:
        """Write the live actual positions and status words into the block being read."""
        t = self.table
        for name, a in self.map.axes.items():
            if a.actual_table == table:
                regs = self.map.to_registers(round(t.position(name) * a.actual_scale))
                registers[a.actual - start:a.actual - start + 2] = regs
            if a.rate_actual is not None and a.rate_actual_table == table:
                regs = self.map.to_registers(round(t.rate(name) * a.rate_actual_scale))
                registers[a.rate_actual - start:a.rate_actual - start + 2] = regs
            if a.status_table == table:
                moving, _ = t.status(name)
                word = (moving << a.moving_bit) | (t.in_position(name, self.tolerance_deg) << a.in_position_bit)
                if not t.interlock_closed:
                    word |= 1 << a.fault_bit
                    if a.interlock_bit is not None:
                        word |= 1 << a.interlock_bit
                registers[a.status - start] = word

    def _trace(self, sending: bool, packet: bytes) -> bytes:
        if not sending:
            return packet
        hits, self._pending = self._pending, Hits()
        if "drop_connection" in hits:
            if self.serial_port is None:  # on a serial port only the answer is lost (a closed port stays closed)
                for conn in list(self.server.active_connections.values()):
                    conn.close()
            return b""
        if "no_reply" in hits:
            return b""
        if hits.delay_s is not None and self.framer != "rtu":
            # Modbus TCP: the device is slow and serves nothing else meanwhile (pymodbus' server, left to run
            # requests concurrently, answers the late request with the next request's transaction id)
            time.sleep(hits.delay_s)
        if "corrupt" in hits:  # RTU: the CRC no longer matches; TCP: the MBAP length is wrong
            return flip_byte(packet, len(packet) - 1 if self.framer == "rtu" else 5, 0x55)
        return packet

    # -- running ---------------------------------------------------------------------------------
    def start(self, listen: str | None = None, serial_port: str | None = None) -> dict[str, Any]:
        """Start the server: RTU on ``serial_port``, RTU on one end of its own pty pair (``listen`` = ``pty``), else
        TCP on ``listen`` (host:port). Returns the driver's connection settings: on a pty pair the other end's path;
        on ``serial_port`` only the transport (the driver's end of that line is the stand's)."""
        from pymodbus import FramerType
        from pymodbus.server import ModbusSerialServer, ModbusTcpServer

        serial = bool(serial_port) or listen == "pty"
        if serial and self.framer not in (None, "rtu"):
            raise ValueError(f"Modbus on a serial line is RTU: framer {self.framer!r} is for TCP")
        self.framer = self.framer or ("rtu" if serial else "socket")
        framer = FramerType.RTU if self.framer == "rtu" else FramerType.SOCKET
        if listen == "pty" and not serial_port:
            from .pty_pair import PtyPair

            self._line = PtyPair("modbus-emu-pty").start()
            serial_port = self._line.a
        self.serial_port = serial_port
        ready = threading.Event()
        failed: list[Exception] = []
        host, port = parse_listen(None if serial else listen)
        if not serial:
            probe_listen(host, port)  # a busy address as the OSError itself, not pymodbus' log line and bare error

        async def run() -> None:
            if serial_port:
                self.server = ModbusSerialServer(self._device(), framer=framer, port=serial_port, baudrate=self.baudrate,
                                                 trace_packet=self._trace, identity=self._identity())
            else:
                self.server = ModbusTcpServer(self._device(), framer=framer, address=(host, port), trace_packet=self._trace,
                                              identity=self._identity())
            try:
                await self.server.serve_forever(background=True)
            except Exception as exc:  # noqa: BLE001 - reported by start
                failed.append(exc)
                return
            finally:
                ready.set()
            while self.server.transport is not None:
                await asyncio.sleep(0.05)

        self._loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self._loop.run_until_complete, args=(run(),), name="modbus-emu", daemon=True)
        self._thread.start()
        if not ready.wait(5) or failed:
            if failed:
                self._thread.join(5)  # run() has returned: nothing to shut down
            self.stop()
            where = f"RTU on {serial_port}" if serial_port else f"TCP on {host}:{port}"
            raise RuntimeError(f"Modbus emulator cannot serve {where}: {failed[0] if failed else 'no start within 5 s'}")
        if self._line is not None:
            return {"transport": "rtu", "serial_port": self._line.b}
        if serial_port:
            return {"transport": "rtu"}
        bound = self.server.transport.sockets[0].getsockname()[1]
        return {"transport": "rtu_over_tcp" if self.framer == "rtu" else "tcp", "host": host, "port": bound}

    def stop(self) -> None:
        if self._loop is not None:
            if self.server is not None and self._thread.is_alive():
                asyncio.run_coroutine_threadsafe(self.server.shutdown(), self._loop).result(5)
            self._thread.join(5)
            self._loop.close()
            self._loop = None
        if self._line is not None:
            self._line.stop()
            self._line = None


def serve(listen: str | None, settings: dict[str, Any]) -> None:
    """``metrostand emulate modbus_turntable``: TCP on ``listen``, RTU on a pty pair (``--listen pty``) or on the
    settings' ``serial_port`` (which wins over ``listen``)."""
    emu = ModbusTurntableEmulator(settings)
    conn = emu.start(listen, settings.get("serial_port"))
    where = f" serving RTU on {emu.serial_port}" if emu.serial_port else ""
    serve_until_interrupted(emu.stop, f"Modbus turntable emulator{where}, driver settings {conn} (register map: docs/hardware.md)")
