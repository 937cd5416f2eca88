"""Clocks: wall time for hardware, a simulated clock for simulated stands (settles cost no wall time)."""
from __future__ import annotations

import threading
import time
from typing import Protocol


class Clock(Protocol):
    def now(self) -> float:
        """Seconds since the clock's epoch."""

    def sleep(self, seconds: float) -> None:
        """Let ``seconds`` pass on this clock."""


class WallClock:
    """Real time, seconds since the clock was made."""

    def __init__(self) -> None:
        self._t0 = time.monotonic()

    def now(self) -> float:
        return time.monotonic() - self._t0

    def sleep(self, seconds: float, wake: threading.Event | None = None) -> None:
        """Wait ``seconds``, less when ``wake`` is set (at once if it is set already)."""
        if seconds > 0:
            if wake is None:
                time.sleep(seconds)
            else:
                wake.wait(seconds)


class SimClock:
    """Simulated time: ``sleep`` advances the clock at once."""

    def __init__(self, start: float = 0.0) -> None:
        self._t = float(start)

    def now(self) -> float:
        return self._t

    def sleep(self, seconds: float) -> None:
        if seconds > 0:
            self._t += float(seconds)

    def advance_to(self, t: float) -> None:
        self._t = max(self._t, float(t))
