"""Forward selection of model extensions: which physical cause explains what the model misses.

Each step fits every candidate on top of the current model and tests it against that model (the caller's
test, e.g. a likelihood ratio). The p-values are Bonferroni-adjusted over the step's family of K candidates,
``ln p_adj = min(0, ln p + ln K)``, K counting only the candidates actually tested when the caller says which
(``tested``: a candidate that could not be fitted or has no p is no hypothesis of the family); the candidates are tried in order of adjusted p while it is below α, and
the first one ``take`` accepts (at once, or once confirmed, e.g. on held-out data) extends the model for the
next step. The selection stops when a step has no candidate, none is accepted, or after ``max_steps``.
"""
from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from typing import Callable, Generic, Protocol, Sequence, TypeVar


class Tested(Protocol):
    """A candidate fitted on top of the current model, with the natural log of its test's p-value."""

    @property
    def log_p(self) -> float: ...


M = TypeVar("M")  # a fitted model, in whatever form the caller holds it
C = TypeVar("C", bound=Tested)


@dataclass
class Scored(Generic[M, C]):
    """One candidate of one step: the model it was fitted on, its adjusted ln p, and what became of it."""

    step: int
    current: M
    candidate: C
    log_p_adjusted: float
    verdict: str = ""  # "selected"; "not confirmed": significant but refused by ``take``; "": not tried


@dataclass
class Selection(Generic[M, C]):
    """The result: final model, every scored candidate (steps in order, candidates as built), the chosen chain."""

    model: M
    table: list[Scored[M, C]]
    chosen: list[Scored[M, C]]
    family: int  # candidates tested in the last step that had any (1 when none was)


def forward_select(start: M, candidates: Callable[[M], Sequence[C]], take: Callable[[M, C], M | None], *,
                   alpha: float, max_steps: int, tested: Callable[[C], bool] | None = None) -> Selection[M, C]:
    """Forward selection from ``start`` at family-wise level ``alpha`` per step (0 < alpha < 1).

    ``candidates(model)``: the step's candidates, each already fitted on top of ``model`` and tested;
    ``take(model, candidate)``: the model extended by a significant candidate, or None to refuse it;
    ``tested(candidate)``: whether it was tested (None: all were), the Bonferroni family being the tested ones.
    """
    significance_level(alpha)
    model: M = start
    table: list[Scored[M, C]] = []
    chosen: list[Scored[M, C]] = []
    family = 1
    for step in range(1, max_steps + 1):
        cands = candidates(model)
        if not cands:
            break
        family = max(1, len(cands) if tested is None else sum(1 for c in cands if tested(c)))
        scored = [Scored(step, model, c, min(0.0, c.log_p + math.log(family))) for c in cands]
        table += scored
        extended: M | None = None
        for s in sorted(scored, key=lambda s: s.log_p_adjusted):  # stable: ties in the order built
            if not s.log_p_adjusted < math.log(alpha):
                break
            extended = take(model, s.candidate)
            s.verdict = "not confirmed" if extended is None else "selected"
            if extended is not None:
                chosen.append(s)
                break
        if extended is None:
            break
        model = extended
    return Selection(model, table, chosen, family)


def significance_level(alpha: float | str) -> float:
    """``alpha`` as a float in (0, 1), else ValueError."""
    try:
        a = float(alpha)
    except (TypeError, ValueError):
        raise ValueError(f"the significance level must be a number between 0 and 1, got {alpha!r}") from None
    if not 0.0 < a < 1.0:
        raise ValueError(f"the significance level must be between 0 and 1 (exclusive), got {a:g}")
    return a


def alpha_argument(text: str) -> float:
    """``argparse`` type of an ``--alpha`` option: :func:`significance_level` with its message shown."""
    try:
        return significance_level(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
