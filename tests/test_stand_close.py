"""Closing a stand stops what its device factories started (emulators), so nothing outlives a run."""
from __future__ import annotations

import threading
import time
from pathlib import Path

import pytest

from metrostand.registry import Registry
from metrostand.stand import build_stand, load_stand

STANDS = Path(__file__).resolve().parents[1] / "procedures" / "stands"


@pytest.mark.parametrize("stand", ["emu_serial.yaml", "emu_modbus.yaml"])
def test_closing_an_emulated_stand_stops_its_emulators(stand):
    before = set(threading.enumerate())
    built = build_stand(load_stand(STANDS / stand, Registry()), seed=1)
    started = set(threading.enumerate()) - before
    assert started, "the emulated stand should have started emulator threads"
    built.close()
    deadline = time.monotonic() + 5.0
    while any(t.is_alive() for t in started) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert [t.name for t in started if t.is_alive()] == []
