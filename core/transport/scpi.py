"""SCPI-style messaging shared by the SCPI drivers and emulators (dialect: docs/hardware.md).

Driver side, :class:`ScpiLink`: every message ends with ``;*stb?`` so each exchange also returns the
IEEE 488.2 status byte; its error-queue bit (2) makes the link read ``:syst:err?`` and raise a
:class:`DeviceError` with the instrument's code and message. Replies are parsed strictly (field count,
number formats); a garbled reply is retried by the transport.

Emulator side, :class:`ScpiInstrument`: the error queue and the common commands (``*idn?``, ``*stb?``,
``*cls``, ``:syst:err?``, and the emulator-only ``:emu:fault KIND[,COUNT|inf[,AFTER]]`` / ``:emu:clear``).
"""
from __future__ import annotations

import re

from .emulation import FaultPlan
from .line_server import LineServer
from .serial_line import BadReply, LineTransport
from .stage import Refused

STB_ERROR_QUEUE = 4  # status byte bit 2: error/event queue not empty
DATA_OUT_OF_RANGE = -222  # SCPI error: a value beyond what the instrument accepts (a target beyond a travel limit)
INT = re.compile(r"^[0-9]{1,3}$")
FLOAT = re.compile(r"^[-+]?[0-9]+\.[0-9]+$")
IDN = re.compile(r"^[^,;]+,[^,;]+,[^,;]*,[^,;]*$")
_ERR = re.compile(r'^([-+]?[0-9]+),"([^"]*)"$')
_CMD = re.compile(r"^(\*?[:a-z?]+)\s*(.*)$")


def fields(line: str, patterns: tuple[re.Pattern, ...]) -> list[str]:
    """Split a reply at ``;`` and check each field against its pattern (BadReply if not)."""
    parts = line.split(";")
    if len(parts) != len(patterns):
        raise BadReply(f"expected {len(patterns)} fields, got {len(parts)}")
    for p, pat in zip(parts, patterns):
        if not pat.match(p):
            raise BadReply(f"field {p!r} does not match {pat.pattern}")
    return parts


def _error(line: str) -> tuple[int, str]:
    m = _ERR.match(line)
    if not m:
        raise BadReply(f"not an error-queue entry: {line!r}")
    return int(m.group(1)), m.group(2)


class ScpiLink:
    def __init__(self, io: LineTransport, name: str):
        self.io = io
        self.name = name

    def exchange(self, command: str, patterns: tuple[re.Pattern, ...] = ()) -> list[str]:
        """Send ``command;*stb?``; return the reply fields before the status byte; raise on an error bit."""
        got = self.io.query(f"{command};*stb?", lambda line: fields(line, patterns + (INT,)))
        if int(got[-1]) & STB_ERROR_QUEUE:
            code, msg = self.io.query(":syst:err?", _error)
            raise Refused(self.name, f"instrument error {code} \"{msg}\" after {command!r}", code)
        return got[:-1]

    def identify(self) -> list[str]:
        return self.exchange("*idn?", (IDN,))[0].split(",")


class ScpiInstrument:
    """Emulator base: subclasses implement ``command(head, arg)`` for their own headers; served as lines
    over TCP or a pty by a :class:`LineServer` with the instrument's fault plan."""

    def __init__(self, idn: str, faults: FaultPlan, name: str = "scpi-emu"):
        self.idn = idn
        self.faults = faults
        self.errors: list[str] = []
        self.server = LineServer(self.handle, faults, name=name)

    def start(self, listen: str | None = None) -> str:
        """Serve over TCP (``listen`` = host:port) or a pty (``listen`` = ``pty``); returns the driver's URL."""
        return self.server.start(listen)

    def stop(self) -> None:
        self.server.stop()

    def error(self, code: int, text: str) -> None:
        self.errors.append(f'{code},"{text}"')

    def handle(self, line: str, protocol_error: bool = False) -> str | None:
        if protocol_error:
            self.error(-310, "System error; injected fault")
        replies = [r for part in line.split(";") if part.strip() and (r := self._one(part.strip().lower())) is not None]
        return ";".join(replies) if replies else None

    def _one(self, cmd: str) -> str | None:
        m = _CMD.match(cmd)
        if not m:
            self.error(-102, "Syntax error")
            return None
        head, arg = m.group(1), m.group(2).strip()
        if head == "*idn?":
            return self.idn
        if head == "*stb?":
            return str(STB_ERROR_QUEUE if self.errors else 0)
        if head == "*cls":
            self.errors.clear()
        elif head == ":syst:err?":
            return self.errors.pop(0) if self.errors else '0,"No error"'
        elif head == ":emu:fault":
            kind, *rest = [x.strip() for x in arg.split(",")]
            count = None if rest and rest[0] == "inf" else int(rest[0]) if rest else 1
            self.faults.inject(kind, count, int(rest[1]) if len(rest) > 1 else 0)
        elif head == ":emu:clear":
            self.faults.clear()
        else:
            try:
                return self.command(head, arg)
            except ValueError:
                self.error(-224, f"Illegal parameter value; {arg}")
        return None

    def command(self, head: str, arg: str) -> str | None:
        self.error(-113, f"Undefined header; {head}")
        return None
