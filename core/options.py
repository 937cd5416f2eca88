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


def number(low: float | None = None, high: float | None = None, *, low_open: bool = False) -> Callable[[str], float]:
    """A finite float in [low, high] (``low_open``: > low)."""
    want = "a finite number" + (f" {_bounds(low, high, low_open)}" if low is not None or high is not None else "")

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {want}, got {text!r}") from None
        if not math.isfinite(v) or (low is not None and (v <= low if low_open else v < low)) or (high is not None and v > high):
            raise argparse.ArgumentTypeError(f"expected {want}, got {text!r}")
        return v

    parse.__name__ = "number"  # argparse names the type in its messages
    return parse


def integer(low: int | None = None, high: int | None = None) -> Callable[[str], int]:
    """An int in [low, high]."""
    want = "an integer" + (f" {_bounds(low, high, False)}" if low is not None or high is not None else "")

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {want}, got {text!r}") from None
        if (low is not None and v < low) or (high is not None and v > high):
            raise argparse.ArgumentTypeError(f"expected {want}, got {text!r}")
        return v

    parse.__name__ = "integer"
    return parse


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
