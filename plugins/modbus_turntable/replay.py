"""Replay of a Modbus turntable run: a pymodbus client whose wire is the run log's recorded frames.

Each request the driver builds (pymodbus' own framer, the driver's register encoding) must equal the
recorded request; the recorded response is then decoded by pymodbus' framer and the driver's register
decoding. Modbus TCP transaction ids continue from the recording's first request (the run's identify
request came before its log took bytes).
"""
from __future__ import annotations

from typing import Any, Callable


def scripted_client(settings: dict[str, Any], tape: Any, trace: Callable[[bool, bytes], bytes]) -> Any:
    from pymodbus import FramerType
    from pymodbus.client import ModbusTcpClient

    from metrostand.transport.replaying import divergence
    from metrostand.transport.scripted import packet_dialogue

    tcp = settings.get("transport", "tcp") == "tcp"
    dialogue = packet_dialogue(tape.transport, tape.timeouts)

    class ScriptedClient(ModbusTcpClient):
        """A sync client (framer: the recorded run's) that sends to and receives from the recording."""

        def __init__(self) -> None:
            super().__init__("replay", framer=FramerType.SOCKET if tcp else FramerType.RTU, timeout=0.01, retries=0,
                             trace_packet=trace)
            self.step, self._rx = 0, b""
            if tcp and dialogue:
                self.transaction.next_tid = int.from_bytes(dialogue[0][0][:2], "big") - 1

        @property
        def done(self) -> bool:
            return self.step == len(dialogue)

        def connect(self) -> bool:
            self.socket = self.socket or True  # type: ignore[assignment]
            return True

        def close(self) -> None:
            self.socket = None

        def send(self, request: bytes, addr: tuple | None = None) -> int:
            want = dialogue[self.step][0] if self.step < len(dialogue) else None
            if request != want:
                raise divergence(tape, f"the driver sent the Modbus frame {request.hex()}, the recording has "
                                       f"{want.hex() if want else 'no more frames'}")
            _, replies, late = dialogue[self.step]
            if late:  # the run's driver timed out on this request: no answer in time now either
                self._rx = b""
            else:
                self._rx = replies[-1] if replies and all(replies[-1].startswith(r) for r in replies) else b"".join(replies)
            self.step += 1
            return len(request)

        def recv(self, size: int | None) -> bytes:
            out, self._rx = self._rx, b""
            return out

    return ScriptedClient()
