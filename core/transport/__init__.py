"""Shared transports of the hardware drivers and the emulator-side pieces behind them.

- :mod:`.serial_line` — line transport over pyserial (ports, ptys, ``socket://``): timeouts, retries, reconnects
- :mod:`.framing` — CRC-16/CCITT-FALSE and a resynchronising reader of binary frames
- :mod:`.scripted` — scripted port for byte-exact driver tests and replay
- :mod:`.stage` — the polled-stage logic every turntable driver shares
- :mod:`.emulation`, :mod:`.line_server` — emulator side: scaled clock, emulated table, faults, line server
"""
