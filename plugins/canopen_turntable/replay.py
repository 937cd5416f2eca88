"""Replay of a CANopen turntable run: a canopen Network whose bus is the run log's recorded CAN frames.

Every frame the driver sends (through canopen's SDO client) must equal the next recorded ``tx`` frame;
the frames recorded as received after it (SDO responses, EMCY, boot-up) are then fed to the network,
so canopen's SDO client and EMCY consumer and the driver's decoding parse them again.
"""
from __future__ import annotations

import struct
from typing import Any


def scripted_network(tape: Any) -> Any:
    import canopen

    from metrostand.transport.replaying import divergence
    from metrostand.transport.scripted import packet_dialogue

    dialogue = packet_dialogue(tape.transport)

    class ScriptedNetwork(canopen.Network):
        step = 0

        @property
        def done(self) -> bool:
            return self.step == len(dialogue)

        def send_message(self, can_id: int, data: bytes, remote: bool = False) -> None:
            frame = struct.pack(">I", can_id) + bytes(data)
            want = dialogue[self.step][0] if self.step < len(dialogue) else None
            if frame != want:
                raise divergence(tape, f"the driver sent the CAN frame {frame.hex()}, the recording has "
                                       f"{want.hex() if want else 'no more frames'}")
            self.step += 1
            for rx in dialogue[self.step - 1][1]:
                self.notify(struct.unpack(">I", rx[:4])[0], bytearray(rx[4:]), 0.0)

    return ScriptedNetwork()
