"""The object dictionary of one emulated CiA 402 drive (built in code; the driver uses the same one).

Standard objects: 0x1000 device type, 0x1001 error register, 0x1008/0x1009/0x100A name and versions,
0x1018 identity, 0x603F error code, 0x6040 controlword, 0x6041 statusword, 0x6060/0x6061 modes of
operation (1 = profile position, 3 = profile velocity), 0x6064 position actual, 0x606C velocity actual (counts/s),
0x607A target position, 0x607D software position limits, 0x6081 profile velocity, 0x6083 profile acceleration,
0x60FF target velocity (counts/s; profile velocity mode) (all in counts). Manufacturer object 0x2000: counts per degree.
"""
from __future__ import annotations

import canopen
from canopen.objectdictionary import ODRecord, ODVariable, datatypes as dt

EMCY_INTERLOCK = 0xFF10  # manufacturer-specific: safety interlock open
EMCY_INJECTED = 0x8611  # following error (used by the protocol_error fault's EMCY variant)
EMCY_TEXT = {EMCY_INTERLOCK: "interlock open", EMCY_INJECTED: "following error", 0x0000: "error reset"}

SW_READY, SW_SWITCHED_ON, SW_OP_ENABLED, SW_FAULT = 0x0001, 0x0002, 0x0004, 0x0008
SW_VOLTAGE, SW_QUICK_STOP, SW_SWITCH_ON_DISABLED = 0x0010, 0x0020, 0x0040
SW_TARGET_REACHED, SW_SETPOINT_ACK = 0x0400, 0x1000
CW_SHUTDOWN, CW_SWITCH_ON, CW_ENABLE, CW_FAULT_RESET = 0x0006, 0x0007, 0x000F, 0x0080
CW_NEW_SETPOINT, CW_CHANGE_IMMEDIATELY, CW_HALT = 0x0010, 0x0020, 0x0100
PROFILE_POSITION, PROFILE_VELOCITY = 1, 3


def _var(name: str, index: int, sub: int, kind: int, access: str = "rw", default=None) -> ODVariable:
    v = ODVariable(name, index, sub)
    v.data_type, v.access_type, v.default = kind, access, default
    return v


def build_od(counts_per_deg: int = 100000, name: str = "Metrostand-emu CiA402 axis", serial: int = 1) -> canopen.ObjectDictionary:
    od = canopen.ObjectDictionary()
    for args in [("Device type", 0x1000, 0, dt.UNSIGNED32, "ro", 0x00020192),
                 ("Error register", 0x1001, 0, dt.UNSIGNED8, "ro", 0),
                 ("Manufacturer device name", 0x1008, 0, dt.VISIBLE_STRING, "ro", name),
                 ("Manufacturer hardware version", 0x1009, 0, dt.VISIBLE_STRING, "ro", "1.0"),
                 ("Manufacturer software version", 0x100A, 0, dt.VISIBLE_STRING, "ro", "1.0"),
                 ("Error code", 0x603F, 0, dt.UNSIGNED16, "ro", 0),
                 ("Controlword", 0x6040, 0, dt.UNSIGNED16, "rw", 0),
                 ("Statusword", 0x6041, 0, dt.UNSIGNED16, "ro", 0),
                 ("Modes of operation", 0x6060, 0, dt.INTEGER8, "rw", 0),
                 ("Modes of operation display", 0x6061, 0, dt.INTEGER8, "ro", 0),
                 ("Position actual value", 0x6064, 0, dt.INTEGER32, "ro", 0),
                 ("Velocity actual value", 0x606C, 0, dt.INTEGER32, "ro", 0),
                 ("Target position", 0x607A, 0, dt.INTEGER32, "rw", 0),
                 ("Profile velocity", 0x6081, 0, dt.UNSIGNED32, "rw", 0),
                 ("Profile acceleration", 0x6083, 0, dt.UNSIGNED32, "rw", 0),
                 ("Target velocity", 0x60FF, 0, dt.INTEGER32, "rw", 0),
                 ("Counts per degree", 0x2000, 0, dt.UNSIGNED32, "ro", counts_per_deg)]:
        od.add_object(_var(*args))
    ident = ODRecord("Identity object", 0x1018)
    for sub, (n, val) in enumerate([("Vendor-ID", 0x4D53), ("Product code", 0x402), ("Revision number", 0x10000),
                                    ("Serial number", serial)], start=1):
        ident.add_member(_var(n, 0x1018, sub, dt.UNSIGNED32, "ro", val))
    ident.add_member(_var("Highest sub-index", 0x1018, 0, dt.UNSIGNED8, "ro", 4))
    od.add_object(ident)
    lim = ODRecord("Software position limit", 0x607D)
    lim.add_member(_var("Highest sub-index", 0x607D, 0, dt.UNSIGNED8, "ro", 2))
    lim.add_member(_var("Min position limit", 0x607D, 1, dt.INTEGER32, "rw", -360 * counts_per_deg))
    lim.add_member(_var("Max position limit", 0x607D, 2, dt.INTEGER32, "rw", 360 * counts_per_deg))
    od.add_object(lim)
    return od
