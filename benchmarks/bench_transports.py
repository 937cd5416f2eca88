"""Command round-trip time per transport on loopback: median and p99 over N commands (default 3000).

    .venv/bin/python benchmarks/bench_transports.py [N]

SCPI over TCP (socket://) and over a pty, Modbus TCP and RTU-over-TCP (pymodbus server), CANopen on the
python-can virtual bus. Each row but one is a full axis read (position + status of one axis: one exchange
on SCPI and Modbus, three SDO uploads on CANopen); the single CANopen SDO upload is printed for reference.
Needs the test extra (``pip install -c requirements.lock -e '.[test]'``): the recording context comes from
the conformance kit, which is a pytest plugin.
"""
from __future__ import annotations

import statistics
import sys
import time

from metrostand.conformance import recording_context


def _measure(fn, n: int) -> tuple[float, float]:
    for _ in range(50):
        fn()
    samples = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        samples.append(time.perf_counter() - t0)
    samples.sort()
    return statistics.median(samples) * 1e3, samples[int(0.99 * (len(samples) - 1))] * 1e3


def main(n: int = 3000) -> None:
    from metrostand.plugins.canopen_turntable.driver import CanopenTurntable
    from metrostand.plugins.canopen_turntable.emulator import CanopenTurntableEmulator
    from metrostand.plugins.modbus_turntable.driver import ModbusTurntable
    from metrostand.plugins.modbus_turntable.emulator import ModbusTurntableEmulator
    from metrostand.plugins.scpi_turntable.driver import ScpiTurntable
    from metrostand.plugins.scpi_turntable.emulator import ScpiTurntableEmulator

    rows = []
    for label, listen in (("SCPI socket:// (TCP)", None), ("SCPI pty", "pty")):
        emu = ScpiTurntableEmulator()
        ctx, _ = recording_context("bench")
        dev = ScpiTurntable({"url": emu.start(listen)}, ctx)
        rows.append((label, *_measure(lambda: dev._read("outer"), n)))
        dev.close()
        emu.stop()
    for label, framer in (("Modbus TCP", "socket"), ("Modbus RTU over TCP", "rtu")):
        emu = ModbusTurntableEmulator({"framer": framer})
        ctx, _ = recording_context("bench")
        dev = ModbusTurntable(emu.start(), ctx)
        rows.append((label, *_measure(lambda: dev._read("outer"), n)))
        dev.close()
        emu.stop()
    emu = CanopenTurntableEmulator({"channel": "bench"})
    ctx, _ = recording_context("bench")
    dev = CanopenTurntable(emu.start(), ctx)
    rows.append(("CANopen SDO (virtual bus), 1 upload", *_measure(lambda: dev._get("outer", 0x6041), n)))
    rows.append(("CANopen axis read (3 SDO uploads)", *_measure(lambda: dev._read("outer"), n)))
    dev.close()
    emu.stop()
    print(f"command round trip on loopback, {n} commands each")
    print(f"{'transport':40s} {'median ms':>10s} {'p99 ms':>10s}")
    for label, med, p99 in rows:
        print(f"{label:40s} {med:10.3f} {p99:10.3f}")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 3000)
