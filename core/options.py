"""``argparse`` types that check a command-line value where it is given (finite, in range).

A bad value then ends as argparse's one line ``metrostand CMD: argument --step: expected a number > 0,
got '0'`` with status 2, before any work starts.
"""
from __future__ import annotations

import argparse
import math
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
