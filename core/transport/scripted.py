"""A scripted port: the driver-test and replay stand-in for a serial port (like PyMeasure's expected_protocol).

``ScriptedPort([(b"*idn?\\n", b"ACME,T3,1,2\\n"), ...])`` asserts that the driver writes exactly the
scripted bytes, in order, and answers each write with the scripted reply. Replay builds the dialogue
from the raw bytes of a run log (:func:`dialogue_from_records`) and so re-parses them through the
driver's real code.
"""
from __future__ import annotations

from typing import Callable, Iterable


class ScriptMismatch(AssertionError):
    """The driver wrote something other than the script (or the log) says."""


class ScriptedPort:
    timeout: float | None = 0.0

    def __init__(self, dialogue: Iterable[tuple[bytes, bytes]], mismatch: Callable[[str], Exception] = ScriptMismatch):
        self.dialogue = list(dialogue)
        self.mismatch = mismatch  # builds the exception raised when the driver writes something else (replay: a Divergence)
        self.step = 0
        self._tx = b""
        self._rx = bytearray()
        self.closed = False

    @property
    def in_waiting(self) -> int:
        return len(self._rx)

    @property
    def done(self) -> bool:
        return self.step == len(self.dialogue) and not self._tx

    def write(self, data: bytes) -> int:
        self._tx += data
        while self.step < len(self.dialogue):
            want, reply = self.dialogue[self.step]
            if not want.startswith(self._tx[: len(want)]) or not self._tx.startswith(want[: len(self._tx)]):
                raise self.mismatch(f"step {self.step}: driver wrote {self._tx!r}, script expects {want!r}")
            if len(self._tx) < len(want):
                break
            self._tx = self._tx[len(want):]
            self._rx += reply
            self.step += 1
        else:
            if self._tx:
                raise self.mismatch(f"driver wrote {self._tx!r} after the end of the script")
        return len(data)

    def read(self, size: int = 1) -> bytes:
        out = bytes(self._rx[:size])
        del self._rx[:size]
        return out

    def reset_input_buffer(self) -> None:
        self._rx.clear()

    def close(self) -> None:
        self.closed = True


def dialogue_from_records(records: Iterable[tuple[str, bytes]]) -> list[tuple[bytes, bytes]]:
    """(direction, data) records of a run log -> (bytes written, bytes answered) pairs."""
    out: list[tuple[bytes, bytes]] = []
    for direction, data in records:
        if direction == "tx":
            if out and not out[-1][1]:
                out[-1] = (out[-1][0] + data, b"")
            else:
                out.append((data, b""))
        elif out:
            out[-1] = (out[-1][0], out[-1][1] + data)
    return out


def packet_dialogue(records: Iterable[tuple[str, bytes]]) -> list[tuple[bytes, list[bytes]]]:
    """(direction, data) records of a packet transport (Modbus frames, CAN frames) -> one (packet written,
    packets received after it) pair per packet written; what arrived before the first write is dropped."""
    out: list[tuple[bytes, list[bytes]]] = []
    for direction, data in records:
        if direction == "tx":
            out.append((data, []))
        elif out:
            out[-1][1].append(data)
    return out
