"""The signals that stop a run or a foreground server, each with the same teardown: Ctrl-C (SIGINT), SIGTERM (what
``kill``, ``timeout``, systemd and CI cancels send) and SIGHUP (the terminal closed)."""
from __future__ import annotations

import signal
import threading
from typing import Any, Callable

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


def name(signum: int) -> str:
    """``SIGTERM``, ``SIGHUP``, ... for a signal number."""
    return signal.Signals(signum).name


def install(handler: Callable[[int, Any], None]) -> Callable[[], None]:
    """Handle each of :data:`STOP_SIGNALS` with ``handler(signum, frame)``; returns what restores the handlers before
    (nothing is installed outside the main thread, where Python cannot set handlers)."""
    if threading.current_thread() is not threading.main_thread():
        return lambda: None
    old = {s: signal.signal(s, handler) for s in STOP_SIGNALS}

    def restore() -> None:
        for s, h in old.items():
            signal.signal(s, h)

    return restore
