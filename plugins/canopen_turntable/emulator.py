"""Emulated CiA 402 drives on a python-can virtual bus: one canopen LocalNode per axis, in-process.

Each drive runs the CiA 402 state machine (controlword 0x6040 / statusword 0x6041) in profile
position mode; a rising new-set-point bit starts a move to 0x607A on AxisKinematics; target reached
is statusword bit 10. Faults act on the SDO channel (no reply: the request is acted on, the response
lost; late reply, a malformed response, an SDO abort or an EMCY for ``protocol_error``, a communication
reset with boot-up for ``drop_connection``) and on the drive (stuck axis; an open interlock is a drive fault with EMCY 0xFF10).

Profile velocity mode (0x6060 = 3): with the drive enabled and the halt bit clear the axis ramps to the target
velocity 0x60FF (counts/s) at its ``max_accel_deg_s2`` and holds it; halt ramps it down. Velocity actual 0x606C is the
table's measured rate (true rate plus uniform noise within ±``rate_noise_deg_s``) in whole counts/s: stated accuracy
``rate_accuracy_deg_s`` = ±(``rate_noise_deg_s`` + 0.5 / counts_per_deg) deg/s. A velocity above the axis' limit is
refused with SDO abort 0x06090030 (value range).
"""
from __future__ import annotations

import struct
import threading
from typing import Any, Mapping

from metrostand.devices import AxisLimits
from metrostand.transport.emulation import EmulatedTable, Fault

from . import od as o

ABORT_CANNOT_TRANSFER = 0x08000020
ABORT_VALUE_RANGE = o.ABORTS_VALUE_RANGE[0]


class Drive:
    """The CiA 402 logic of one axis, attached to its LocalNode through read and write callbacks."""

    def __init__(self, axis: str, node: Any, table: EmulatedTable, counts_per_deg: int):
        self.axis, self.node, self.table, self.cpd = axis, node, table, counts_per_deg
        self.state = "switch_on_disabled"
        self.mode = 0
        self.cw = 0
        self.target = 0
        self.target_velocity = 0
        self.error_code = 0
        self.soft_limits: dict[int, int] = {}  # 0x607D sub 1 (min) and 2 (max) as written, counts
        node.add_read_callback(self.on_read)
        node.add_write_callback(self.on_write)

    def on_read(self, index: int, subindex: int, od: Any) -> int | None:
        t = self.table
        if index == 0x6041:
            return self.statusword()
        if index == 0x6064:
            return round(t.position(self.axis) * self.cpd)
        if index == 0x606C:
            return round(t.rate(self.axis) * self.cpd)
        if index == 0x6061:
            return self.mode
        if index == 0x603F:
            return self.error_code
        if index == 0x607D and subindex in (1, 2):  # the written software limits, within the drive's own travel
            lim = t.limits[self.axis]
            written = self.soft_limits.get(subindex)
            if subindex == 1:
                return max(round(lim.min_deg * self.cpd), written if written is not None else -2**31)
            return min(round(lim.max_deg * self.cpd), written if written is not None else 2**31 - 1)
        return None

    def statusword(self) -> int:
        base = {"switch_on_disabled": o.SW_SWITCH_ON_DISABLED, "ready": o.SW_READY | o.SW_QUICK_STOP,
                "switched_on": o.SW_READY | o.SW_SWITCHED_ON | o.SW_QUICK_STOP,
                "enabled": o.SW_READY | o.SW_SWITCHED_ON | o.SW_OP_ENABLED | o.SW_QUICK_STOP, "fault": o.SW_FAULT}[self.state]
        if self.state == "enabled" and self.table.in_position(self.axis, 0.5 / self.cpd + 1e-9):
            base |= o.SW_TARGET_REACHED
        if self.cw & o.CW_NEW_SETPOINT:
            base |= o.SW_SETPOINT_ACK
        return base | o.SW_VOLTAGE

    def on_write(self, index: int, subindex: int, od: Any, data: bytes) -> None:
        if index == 0x6060:
            self.mode = struct.unpack("<b", data)[0]
        elif index == 0x607A:
            self.target = struct.unpack("<i", data)[0]
        elif index == 0x607D:
            self.soft_limits[subindex] = struct.unpack("<i", data)[0]
        elif index == 0x60FF:
            self.target_velocity = struct.unpack("<i", data)[0]
            if self.mode == o.PROFILE_VELOCITY and self.state == "enabled" and not self.cw & o.CW_HALT:
                self._spin()
        elif index == 0x6040:
            self.controlword(struct.unpack("<H", data)[0])

    def _spin(self) -> None:
        why = self.table.spin(self.axis, self.target_velocity / self.cpd)
        if why and "interlock" not in why:
            from canopen.sdo import SdoAbortedError

            raise SdoAbortedError(ABORT_VALUE_RANGE)

    def controlword(self, cw: int) -> None:
        rising, falling, was = cw & ~self.cw, self.cw & ~cw, self.state
        self.cw = cw
        if cw & o.CW_HALT and self.state != "enabled":  # a halt to a drive that holds still anyway
            self.table.stop_requests.append(self.axis)
        if self.state == "fault":
            if rising & o.CW_FAULT_RESET and self.table.interlock_closed:
                self.state, self.error_code = "switch_on_disabled", 0
                self.node.emcy.reset()
            return
        low = cw & 0x0F
        if not cw & 0x02:
            self.state = "switch_on_disabled"
        elif low & 0x07 == 0x06:
            self.state = "ready"
        elif low == 0x07 and self.state in ("ready", "switched_on", "enabled"):
            self.state = "switched_on"
        elif low == 0x0F and self.state in ("switched_on", "enabled"):
            self.state = "enabled"
        if self.state != "enabled":
            self.table.stop(self.axis, commanded=False)
            return
        if self.mode == o.PROFILE_VELOCITY:
            if cw & o.CW_HALT:
                self.table.stop(self.axis)
            elif falling & o.CW_HALT or was != "enabled":
                self._spin()
            return
        if self.mode != o.PROFILE_POSITION:
            return
        if cw & o.CW_HALT:
            self.table.stop(self.axis)
        elif rising & o.CW_NEW_SETPOINT:
            why = self.table.move(self.axis, self.target / self.cpd)
            if why and "interlock" not in why:
                from canopen.sdo import SdoAbortedError

                raise SdoAbortedError(ABORT_VALUE_RANGE)

    def fault(self, code: int) -> None:
        self.state, self.error_code = "fault", code
        self.table.stop(self.axis, commanded=False)
        self.node.emcy.send(code, register=0x01)

    def reset_communication(self) -> None:
        self.state, self.mode, self.cw = "switch_on_disabled", 0, 0
        self.table.stop(self.axis, commanded=False)
        self.node.network.send_message(0x700 + self.node.id, b"\x00")  # boot-up


class CanopenTurntableEmulator:
    def __init__(self, settings: Mapping[str, Any] | None = None):
        s = dict(settings or {})
        self.channel = s.get("channel", "metrostand-can")
        self.interface = s.get("interface", "virtual")
        self.nodes = dict(s.get("nodes", {"outer": 1, "middle": 2, "inner": 3}))
        self.cpd = int(s.get("counts_per_deg", 100000))
        limits = {a: AxisLimits(**v) for a, v in s.get("limits", {}).items()}
        self.table = EmulatedTable(tuple(self.nodes), speed=s.get("speed", 1.0), limits=limits,
                                   settle_s=s.get("settle_s", 0.2), schedule=s.get("faults", ()),
                                   rate_noise_deg_s=s.get("rate_noise_deg_s", 0.0))
        self.rate_accuracy_deg_s = self.table.rate_accuracy_deg_s + 0.5 / self.cpd
        table_state = self.table.faults.on_state
        self.table.faults.on_state = lambda f, active: (table_state(f, active), self._on_state(f, active))
        self.drives: dict[str, Drive] = {}
        self.network: Any = None
        self._mute = False  # responses are dropped while set (no_reply)
        self._delayed: list[threading.Timer] = []  # delayed replies still to come; cancelled on stop

    def _on_state(self, fault: Fault, active: bool) -> None:
        if fault.kind == "interlock" and active:
            for d in self.drives.values():
                d.fault(o.EMCY_INTERLOCK)

    def _on_sdo(self, drive: Drive, can_id: int, data: bytes, timestamp: float) -> None:
        hits = self.table.faults.take()
        node = drive.node
        if "drop_connection" in hits:
            for d in self.drives.values():
                d.reset_communication()
            return
        if "no_reply" in hits:  # the drive acts on the request, its response is lost
            self._mute = True
            try:
                node.sdo.on_request(can_id, data, timestamp)
            finally:
                self._mute = False
            return
        if "protocol_error" in hits:
            if hits["protocol_error"].params.get("emcy"):
                drive.fault(o.EMCY_INJECTED)
            else:
                index, sub = struct.unpack_from("<HB", data, 1)
                self.network.send_message(node.sdo.tx_cobid, struct.pack("<BHBL", 0x80, index, sub, ABORT_CANNOT_TRANSFER))
                return
        if "corrupt" in hits:
            self.network.send_message(node.sdo.tx_cobid, b"\xff" * 8)
            return
        if hits.delay_s is not None:
            timer = threading.Timer(hits.delay_s, node.sdo.on_request, (can_id, data, timestamp))
            self._delayed = [t for t in self._delayed if t.is_alive()] + [timer]
            timer.start()
            return
        node.sdo.on_request(can_id, data, timestamp)

    def start(self) -> dict[str, Any]:
        """Join the bus; returns the driver's connection settings."""
        import canopen

        self.network = canopen.Network()
        self.network.NOTIFIER_CYCLE = 0.05  # prompt shutdown
        self.network.connect(interface=self.interface, channel=self.channel, receive_own_messages=False)
        send = self.network.send_message
        self.network.send_message = lambda can_id, data, remote=False: None if self._mute else send(can_id, data, remote)
        for axis, node_id in self.nodes.items():
            node = canopen.LocalNode(node_id, o.build_od(self.cpd, serial=node_id))
            self.network.add_node(node)
            drive = Drive(axis, node, self.table, self.cpd)
            self.network.unsubscribe(node.sdo.rx_cobid, node.sdo.on_request)
            self.network.subscribe(node.sdo.rx_cobid, lambda cid, data, ts, d=drive: self._on_sdo(d, cid, data, ts))
            self.drives[axis] = drive
        return {"interface": self.interface, "channel": self.channel, "nodes": self.nodes}

    def stop(self) -> None:
        for timer in self._delayed:  # a reply due after the bus is gone would raise in its thread
            timer.cancel()
        self._delayed = []
        if self.network is not None:
            self.network.disconnect()
            self.network = None
