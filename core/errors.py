"""Errors the user can fix: the CLI shows each as one line ``metrostand CMD: FILE[:LINE[:COL]]: what — what to do``.

The project's own expected exceptions (``ValidationFailed``, ``LimitViolation``, ``PluginError``,
``DatasetError``, ...) derive from :class:`UserError`; :func:`as_user_error` also turns the operating
system's errors on input files into one. The CLI (core/cli.py) is the one place that prints them.

Exit statuses of ``metrostand``: 0 success, 1 an unexpected error (a bug: run with ``--debug`` for the
traceback), 2 an expected error (bad input, bad file, unknown name, target beyond a limit), 3 a run
aborted by the operator or a calibration that fails its checks, 4 device fault during a run, 5 replay
divergence, 6 a run whose verdict is FAIL (a measurement outside its limits), 7 a run whose verdict is ERROR
(a measurement could not be made: its analysis raised), 141 (128 + SIGPIPE, what a shell reports for a tool
killed by SIGPIPE) standard output closed by its reader before the output ended (``metrostand … | head``) by a
command that would have ended with 0 or stopped there (a run keeps its 3, 4, 6, 7: :mod:`metrostand.output`).
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

EXIT_BUG = 1
EXIT_USER = 2
EXIT_SUSPECT = 3
EXIT_FAIL = 6
EXIT_ERROR = 7
EXIT_PIPE = 141


class UserError(Exception):
    """An expected error (bad file, bad data, damaged log, unknown name) with where it is and what to do.

    ``file`` (and ``line``/``col``, 1-based) say where; ``what`` what is wrong; ``hint`` what to do.
    The CLI prints each of :meth:`lines` after ``metrostand CMD:`` and exits with :attr:`status`.
    """

    status = EXIT_USER

    def __init__(self, what: str, *, file: str | Path | None = None, line: int | None = None,
                 col: int | None = None, hint: str | None = None):
        self.what, self.file, self.line, self.col, self.hint = what, file, line, col, hint
        super().__init__(str(self))

    def __str__(self) -> str:
        where = "" if self.file is None else ":".join(str(x) for x in (self.file, self.line, self.col) if x) + ": "
        return where + self.what + (f" — {self.hint}" if self.hint else "")

    def lines(self) -> list[str]:
        """The error as printed: one line (several only for independent problems, e.g. one per file issue)."""
        return [str(self)]


class SuspectResult(UserError):
    """A result its own checks reject (a calibration outside its χ² band or with gross outliers, a run log with
    points missing) asked to be used further (a budget, a certificate) without the option that accepts it: exit 3."""

    status = EXIT_SUSPECT


def read_text(path: str | Path, what: str = "text") -> str:
    """A UTF-8 file's text; a missing, unreadable or binary file is a :class:`UserError` naming it."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise UserError("no such file", file=path, hint="check the path") from None
    except IsADirectoryError:
        raise UserError(f"is a folder, expected a {what} file", file=path) from None
    except OSError as exc:
        raise UserError(f"cannot read: {exc.strerror}", file=path) from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        col = exc.start - (data.rfind(b"\n", 0, exc.start) + 1) + 1
        raise UserError(f"not a {what} file (byte 0x{data[exc.start]:02x} is not UTF-8 text)", file=path, line=line,
                        col=col, hint=f"give the {what} file, not a binary one") from None


def read_json(path: str | Path, hint: str) -> tuple[Any, str]:
    """The JSON value in ``path`` and its text; a missing, binary or non-JSON file is a :class:`UserError` naming it
    (``hint``: what to give instead). For a file whose shape its reader checks itself; :func:`read_document` checks
    a document's ``format``."""
    import json

    text = read_text(path, "JSON")
    try:
        return json.loads(text), text
    except json.JSONDecodeError as exc:
        raise UserError(f"not JSON ({exc.msg})", file=path, line=exc.lineno, col=exc.colno, hint=hint) from None


def read_document(path: str | Path, fmt: str, hint: str) -> tuple[dict, str]:
    """The JSON document of format ``fmt`` in ``path`` and its text; a missing, binary or non-JSON file or one of
    another format is a :class:`UserError` naming it (``hint``: what to give instead)."""
    doc, text = read_json(path, hint)
    if not isinstance(doc, dict) or doc.get("format") != fmt:
        raise UserError(f"not a {fmt} document", file=path, hint=hint)
    return doc, text


def as_user_error(exc: BaseException) -> UserError | None:
    """The expected error ``exc`` is, or ``None`` when it is a bug.

    Besides :class:`UserError` itself: the operating system's errors on a named file (missing, a folder,
    no permission) and a connection refused or reset by a device (with the address when known).
    """
    if isinstance(exc, UserError):
        return exc
    if isinstance(exc, OSError) and exc.filename is not None:
        what = {FileNotFoundError: "no such file", IsADirectoryError: "is a folder, expected a file",
                NotADirectoryError: "a part of the path is not a folder"}.get(type(exc), f"cannot open: {exc.strerror}")
        return UserError(what, file=exc.filename, hint="check the path")
    if isinstance(exc, (ConnectionError, TimeoutError)):
        return UserError(f"device connection failed: {exc.strerror or exc}",
                         hint="is the device (or its emulator: metrostand emulate) running at the stand file's address?")
    return None
