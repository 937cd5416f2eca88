"""``argparse`` types that check a command-line value where it is given (finite, in range, an output path that can be
written).

A bad value then ends as argparse's one line ``metrostand CMD: argument --step: expected a number > 0,
got '0'`` with status 2, before any work starts.
"""
from __future__ import annotations

import argparse
import math
import tempfile
from pathlib import Path
from typing import Callable


def _bounds(low: float | None, high: float | None, low_open: bool) -> str:
    parts = [f"{'>' if low_open else '>='} {low:g}" if low is not None else "", f"<= {high:g}" if high is not None else ""]
    return " and ".join(p for p in parts if p)


def _checked(convert: Callable[[str], float], want: str, ok: Callable[[float], bool], name: str) -> Callable[[str], float]:
    """An argparse type: ``convert`` the text, then ``ok`` it; else argparse's error ``expected WANT, got 'TEXT'``."""

    def parse(text: str):
        try:
            v = convert(text)
        except ValueError:
            v = None
        if v is None or not ok(v):
            raise argparse.ArgumentTypeError(f"expected {want}, got {text!r}")
        return v

    parse.__name__ = name  # argparse names the type in its messages
    return parse


def number(low: float | None = None, high: float | None = None, *, low_open: bool = False) -> Callable[[str], float]:
    """A finite float in [low, high] (``low_open``: > low)."""
    want = "a finite number" + (f" {_bounds(low, high, low_open)}" if low is not None or high is not None else "")
    return _checked(float, want, lambda v: math.isfinite(v) and (low is None or (v > low if low_open else v >= low))
                    and (high is None or v <= high), "number")


def integer(low: int | None = None, high: int | None = None) -> Callable[[str], int]:
    """An int in [low, high]."""
    want = "an integer" + (f" {_bounds(low, high, False)}" if low is not None or high is not None else "")
    return _checked(int, want, lambda v: (low is None or v >= low) and (high is None or v <= high), "integer")


def integers(low: int | None = None, high: int | None = None) -> Callable[[str], list[int]]:
    """A comma-separated list of ints, each in [low, high]."""
    one = integer(low, high)

    def parse(text: str) -> list[int]:
        items = [s for s in text.split(",") if s.strip()]
        if not items:
            raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}")
        return [one(s.strip()) for s in items]

    parse.__name__ = "integers"
    return parse


def _creatable(path: Path) -> str:
    """Why ``path`` cannot be created ('' if it can): its nearest existing ancestor must be a folder a file can be
    made in (tried with a temporary file, removed at once: permission bits say nothing for root or /proc)."""
    for parent in path.absolute().parents:
        if not parent.exists():
            continue
        if not parent.is_dir():
            return f"{parent} is a file, not a folder"
        try:
            with tempfile.TemporaryFile(dir=parent):
                return ""
        except OSError as exc:
            return f"cannot create a file in {parent} ({exc.strerror})"
    return ""


def output_file(text: str) -> str:
    """An argparse type: the path of a file a command will write, checked before any work starts (not a folder, not
    below a file, in a folder that exists or can be made and can be written)."""
    path = Path(text)
    problem = "is a folder, expected the file to write" if path.is_dir() else _creatable(path)
    if problem:
        raise argparse.ArgumentTypeError(f"{text}: {problem}")
    return text


def output_folder(text: str) -> str:
    """An argparse type: a folder a command will write files into, checked like :func:`output_file`."""
    path = Path(text)
    if path.exists() and not path.is_dir():
        problem = "is a file, expected a folder to write into"
    else:
        problem = _creatable(path / "x")
    if problem:
        raise argparse.ArgumentTypeError(f"{text}: {problem}")
    return text
