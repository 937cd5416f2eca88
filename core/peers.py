"""What ``DeviceContext.peer(name)`` hands a device: the other device, with the stage reads it makes recorded as its own.

A sensor that reads the stage it is mounted on inside ``capture`` (``stage.position()``,
docs/adding-a-sensor-type.md) talks to the stage without the engine: a hardware stage sends bytes for
it, between the engine's own exchanges. :class:`PeerView` forwards every attribute to the device and
reports each stage read (:data:`READS`: ``position``, ``rate``, ``position_at``) with its answer to
``record(op, fields)``; the run log holds it on the stage's ``/stage/<name>/state`` with
``by: <the reading device>``, in the order it happened. A replay hands the device the replayed stage
through the same view; the reads a replayed peer does not make again (core's generic replay sensor
returns the recorded readings without running the sensor's code) are made on its behalf, in their
place (:meth:`metrostand.replay.Tape.expect`), so that a byte-level replayed driver re-reads their
bytes in the recorded order. ``caller()`` names the device whose read is in progress ("" for the engine).
"""
from __future__ import annotations

import contextvars
from contextlib import contextmanager
from typing import Any, Callable, Iterator

READS: dict[str, tuple[tuple[str, ...], str]] = {
    "position": ((), "angles_deg"),
    "rate": ((), "rates_deg_s"),
    "position_at": (("t_s",), "angles_deg"),
}
"""The stage reads a peer's calls are recorded for, as the engine's are: op -> (its arguments, the field of its answer)."""

_CALLER: contextvars.ContextVar[str] = contextvars.ContextVar("metrostand_peer_caller", default="")


def caller() -> str:
    """The device whose read through a :class:`PeerView` is in progress ("" when the engine calls)."""
    return _CALLER.get()


@contextmanager
def calling(by: str) -> Iterator[None]:
    """Calls made inside are ``by``'s (a peer's read, or a replay making it on the peer's behalf)."""
    token = _CALLER.set(by)
    try:
        yield
    finally:
        _CALLER.reset(token)


class PeerView:
    """``device`` as ``by`` sees it: every attribute forwarded; each stage read in :data:`READS` made as ``by``'s
    and passed to ``record(op, fields)`` once it has answered."""

    def __init__(self, device: Any, by: str, record: Callable[[str, dict[str, Any]], None]):
        self._device, self._by, self._record = device, by, record

    def __getattr__(self, name: str) -> Any:
        attr = getattr(self._device, name)
        if name not in READS or not callable(attr):
            return attr
        params, answer = READS[name]

        def read(*args: Any, **kw: Any) -> Any:
            with calling(self._by):
                out = attr(*args, **kw)
            self._record(name, {**dict(zip(params, args)), **kw, answer: out})
            return out

        return read

    def __repr__(self) -> str:
        return f"PeerView({self._device!r}, by={self._by!r})"
