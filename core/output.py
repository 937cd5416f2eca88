"""Standard output when its reader has gone (``metrostand run … | head``, ``| grep -q``): no error of the command.

:func:`say` prints a line of a command's output and drops it when standard output is closed, so that a run goes
on and keeps its status; core/cli.py sends the rest of the output to the null device and exits with the
command's status, or 141 (:data:`metrostand.errors.EXIT_PIPE`) when that was 0 or the command stopped there.
:func:`with_unit` writes a value with its unit, a dimensionless one (unit ``1``) without.
"""
from __future__ import annotations

import select
import sys


def stdout_closed() -> bool:
    """Whether standard output is a pipe or socket whose reader has gone: its descriptor polls as an error or a
    hang-up. A file, a terminal or a captured stream (no descriptor) is never closed."""
    try:
        poll = select.poll()
        poll.register(sys.stdout.fileno(), select.POLLOUT)
        return any(ev & (select.POLLERR | select.POLLHUP) for _, ev in poll.poll(0))
    except (AttributeError, OSError, ValueError):  # no poll (Windows), no descriptor
        return False


DROPPED: list[str] = []  # what :func:`say` could not print (core/cli.py: a command's 0 becomes 141)


def say(text: str) -> None:
    """Print ``text`` on standard output; dropped (and kept in :data:`DROPPED`) when its reader has gone (any other
    write error is raised)."""
    try:
        print(text)
    except BrokenPipeError:
        if not stdout_closed():
            raise
        DROPPED.append(text)


def with_unit(text: str, unit: str | None) -> str:
    """``text`` (a value, a value ± its σ) followed by ``unit``; alone for a dimensionless quantity (``1``, none)."""
    return text if unit in (None, "", "1") else f"{text} {unit}"
