"""Completion status of a device action (like bluesky's ``Status``): wait on it with a timeout."""
from __future__ import annotations

import threading
from typing import Callable


class DeviceError(RuntimeError):
    """A device failed in a way the caller must handle (the engine then runs the teardown)."""

    teardown = None  # the run's TeardownReport when this error ended a run (set by the runner)

    def __init__(self, device: str, message: str):
        super().__init__(f"{device}: {message}")
        self.device = device


class StatusTimeout(DeviceError):
    """An action did not finish within the time it was given."""


class Status:
    """Finishes once, with success or with an exception; thread safe.

    ``wait(timeout)`` blocks until done and re-raises the failure. A status created with a
    ``waiter`` (the simulated devices' way of advancing their simulated clock) runs the waiter
    inside ``wait`` instead of blocking on an event.
    """

    def __init__(self, waiter: Callable[[float | None], None] | None = None):
        self._event = threading.Event()
        self._exc: BaseException | None = None
        self._callbacks: list[Callable[[Status], None]] = []
        self._lock = threading.Lock()
        self._waiter = waiter

    @property
    def done(self) -> bool:
        return self._event.is_set()

    @property
    def success(self) -> bool:
        return self.done and self._exc is None

    @property
    def exception(self) -> BaseException | None:
        return self._exc

    def set_finished(self) -> None:
        self._finish(None)

    def set_exception(self, exc: BaseException) -> None:
        self._finish(exc)

    def _finish(self, exc: BaseException | None) -> None:
        with self._lock:
            if self._event.is_set():
                return
            self._exc = exc
            self._event.set()
            callbacks, self._callbacks = self._callbacks, []
        for cb in callbacks:
            cb(self)

    def add_callback(self, cb: Callable[[Status], None]) -> None:
        with self._lock:
            if not self._event.is_set():
                self._callbacks.append(cb)
                return
        cb(self)

    def wait(self, timeout: float | None = None) -> None:
        """Block until done (``timeout`` in seconds of the device's clock); raise its failure."""
        if self._waiter is not None and not self.done:
            self._waiter(timeout)
        elif not self._event.wait(timeout):
            raise StatusTimeout("status", f"not done within {timeout} s")
        if self._exc is not None:
            raise self._exc

    @classmethod
    def finished(cls) -> Status:
        st = cls()
        st.set_finished()
        return st
