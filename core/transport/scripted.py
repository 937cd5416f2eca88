"""A scripted port: the driver-test and replay stand-in for a serial port (like PyMeasure's expected_protocol).

``ScriptedPort([(b"*idn?\\n", b"ACME,T3,1,2\\n"), ...])`` asserts that the driver writes exactly the
scripted bytes, in order, and answers each write with the scripted reply. Replay builds the dialogue
from the raw bytes of a run log (:func:`dialogue_from_records`) and so re-parses them through the
driver's real code.
"""
from __future__ import annotations

import time
from typing import Callable, Iterable, Sequence

Entry = tuple[bytes, bytes] | tuple[bytes, bytes, bool]  # (written, answered[, answered only after a timeout])


class ScriptMismatch(AssertionError):
    """The driver wrote something other than the script (or the log) says."""


class ScriptedPort:
    """``dialogue`` entries ``(written, answer)`` or ``(written, answer, late)``: a late answer arrives
    ``late_after_s`` (wall seconds) after its request, so that the driver's read times out first, as it
    did in the recorded run."""

    timeout: float | None = 0.0

    def __init__(self, dialogue: Iterable[Entry], mismatch: Callable[[str], Exception] = ScriptMismatch,
                 late_after_s: float = 0.0):
        self.dialogue = list(dialogue)
        self.mismatch = mismatch  # builds the exception raised when the driver writes something else (replay: a Divergence)
        self.late_after_s = late_after_s
        self.step = 0
        self._tx = b""
        self._rx = bytearray()
        self._late: list[tuple[float, bytes]] = []  # (due, answer)
        self.closed = False

    def _arrived(self) -> None:
        now = time.monotonic()
        while self._late and self._late[0][0] <= now:
            self._rx += self._late.pop(0)[1]

    @property
    def in_waiting(self) -> int:
        self._arrived()
        return len(self._rx)

    @property
    def done(self) -> bool:
        return self.step == len(self.dialogue) and not self._tx

    def write(self, data: bytes) -> int:
        self._tx += data
        while self.step < len(self.dialogue):
            want, reply, *late = self.dialogue[self.step]
            if not want.startswith(self._tx[: len(want)]) or not self._tx.startswith(want[: len(self._tx)]):
                raise self.mismatch(f"step {self.step}: driver wrote {self._tx!r}, script expects {want!r}")
            if len(self._tx) < len(want):
                break
            self._tx = self._tx[len(want):]
            if late and late[0]:
                self._late.append((time.monotonic() + self.late_after_s, reply))
            else:
                self._rx += reply
            self.step += 1
        else:
            if self._tx:
                raise self.mismatch(f"driver wrote {self._tx!r} after the end of the script")
        return len(data)

    def arrive(self, data: bytes) -> None:
        """``data`` arrives unasked (a late reply to an earlier command, line noise): the next read finds it."""
        self._rx += data

    def read(self, size: int = 1) -> bytes:
        self._arrived()
        out = bytes(self._rx[:size])
        del self._rx[:size]
        return out

    def reset_input_buffer(self) -> None:
        self._rx.clear()

    def close(self) -> None:
        self.closed = True


def dialogue_from_records(records: Iterable[tuple[str, bytes]], timeouts: Sequence[int] = ()) -> list[Entry]:
    """(direction, data) records of a run log -> (bytes written, bytes answered, late) entries.

    ``timeouts``: record counts at which the driver gave up waiting (replay's ``Tape.timeouts``); the
    answer to the write before such a point arrived after the driver's read had timed out (late), and
    the next write starts a new entry (a retry, not the rest of the same request).
    """
    ends = set(timeouts)
    out: list[list] = []
    closed = False  # the last entry ended at a timeout
    for i, (direction, data) in enumerate(records):
        if direction == "tx":
            if out and not out[-1][1] and not closed:
                out[-1][0] += data
            else:
                out.append([data, b"", False])
            closed = False
        elif out:
            out[-1][1] += data
        if i + 1 in ends and out:
            out[-1][2] = closed = True
    return [tuple(e) for e in out]


def packet_dialogue(records: Iterable[tuple[str, bytes]], timeouts: Sequence[int] = ()) -> list[tuple[bytes, list[bytes], bool]]:
    """(direction, data) records of a packet transport (Modbus frames, CAN frames) -> one (packet written,
    packets received after it, late) entry per packet written; what arrived before the first write is
    dropped. ``late`` (``timeouts`` as in :func:`dialogue_from_records`): the driver gave up waiting for
    that answer, so a replay must not deliver it in time."""
    ends = set(timeouts)
    out: list[tuple[bytes, list[bytes], bool]] = []
    for i, (direction, data) in enumerate(records):
        if direction == "tx":
            out.append((data, [], False))
        elif out:
            out[-1][1].append(data)
        if i + 1 in ends and out:
            out[-1] = (out[-1][0], out[-1][1], True)
    return out
