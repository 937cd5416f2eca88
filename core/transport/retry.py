"""Bounded retries of transient faults, each retry logged through ``DeviceContext.record_event``."""
from __future__ import annotations

from typing import Callable, TypeVar

from ..hooks import DeviceContext
from ..status import DeviceError

T = TypeVar("T")


class Transient(Exception):
    """A fault worth another attempt (no reply, garbled reply, lost connection); the message says which."""


def with_retries(ctx: DeviceContext, what: str, retries: int, attempt: Callable[[], T], where: str = "") -> T:
    """Run ``attempt`` up to ``retries + 1`` times while it raises :class:`Transient`; then raise DeviceError."""
    reason = ""
    for k in range(retries + 1):
        if k:
            ctx.record_event("retry", {"device": ctx.name, "command": what, "attempt": k, "reason": reason})
        try:
            return attempt()
        except Transient as exc:
            reason = str(exc)
    on = f" on {where}" if where else ""
    raise DeviceError(ctx.name, f"{what} failed after {retries + 1} attempts{on}: {reason}")
