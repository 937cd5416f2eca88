"""Errors the user can fix: the CLI shows each as one line ``metrostand CMD: FILE[:LINE[:COL]]: what — what to do``."""
from __future__ import annotations

from pathlib import Path


class UserError(Exception):
    """An expected error (bad file, bad data, damaged log, unknown name) with where it is and what to do.

    ``file`` (and ``line``/``col``, 1-based) say where; ``what`` what is wrong; ``hint`` what to do.
    The CLI prints ``str(error)`` after ``metrostand CMD:`` and exits with status 2.
    """

    def __init__(self, what: str, *, file: str | Path | None = None, line: int | None = None,
                 col: int | None = None, hint: str | None = None):
        self.what, self.file, self.line, self.col, self.hint = what, file, line, col, hint
        super().__init__(str(self))

    def __str__(self) -> str:
        where = "" if self.file is None else ":".join(str(x) for x in (self.file, self.line, self.col) if x is not None) + ": "
        return where + self.what + (f" — {self.hint}" if self.hint else "")
