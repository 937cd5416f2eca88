"""Progress of a long command on stderr: a rich bar on a terminal, else one line per stage.

A :class:`Progress` is called as ``progress(done, total)`` within the current stage (``run``: the points of a
procedure) and told of a new stage by :meth:`Progress.stage` (``design``: the search, the bounds, the Monte
Carlo). On a terminal the bar shows the stage, its count, the rate and the time left, and disappears when
closed; otherwise (a log file, a pipe, CI) each stage is one line when it begins, with the seconds since
the command began and its count when it has one; with ``counts`` (``run``'s points) also a line ``done/total``
once ``FIRST_S`` seconds have passed, at each further tenth of the total or after ``LINE_S`` seconds without one,
whichever comes first (a run shorter than ``FIRST_S`` prints none).
"""
from __future__ import annotations

import sys
import time


FIRST_S = 5.0  # off a terminal, no count line before this many seconds (Progress(counts=True))
LINE_S = 5.0  # then a line at each further tenth of the total, or after this many seconds without one


class Progress:
    """Stages and counts of a command ``command`` on stderr; ``bar``: a rich bar (default: stderr is a terminal);
    ``counts``: off a terminal, count lines too (module docstring)."""

    def __init__(self, command: str, label: str = "points", bar: bool | None = None, counts: bool = False) -> None:
        self.command, self.label, self.counts = command, label, counts
        self.bar = None
        self.task = None
        self.t0 = self.t_line = time.perf_counter()
        self.tenth = 0  # the tenths of the total a count line has reported
        if sys.stderr.isatty() if bar is None else bar:
            from rich.console import Console
            from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeRemainingColumn
            from rich.progress import Progress as Bar

            self.bar = Bar(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                           TextColumn("{task.fields[rate]:.1f}/s"), TimeRemainingColumn(), transient=True,
                           console=Console(file=sys.stderr))

    def stage(self, label: str, total: int | None = None) -> None:
        """A new stage ``label`` of ``total`` items (None: not counted)."""
        self.label = label
        if self.bar is None:
            count = f" ({total})" if total is not None else ""
            print(f"metrostand {self.command}: {time.perf_counter() - self.t0:.0f} s: {label}{count}", file=sys.stderr, flush=True)
            return
        if self.task is None:
            self.bar.start()
        else:
            self.bar.remove_task(self.task)
        self.task = self.bar.add_task(label, total=total, rate=0.0)

    def __call__(self, done: int, total: int) -> None:
        """``done`` of ``total`` items of the current stage (the first call begins the stage if none has)."""
        if self.bar is None:
            if self.counts:
                self._line(done, total)
            return
        if self.task is None:
            self.stage(self.label, total)
        elapsed = self.bar.tasks[-1].elapsed  # the mean rate of the stage: results may come in chunks
        self.bar.update(self.task, total=total, completed=done, rate=done / elapsed if elapsed else 0.0)

    def close(self) -> None:
        """Remove the bar (a terminal's); nothing otherwise."""
        if self.bar is not None and self.task is not None:
            self.bar.stop()

    def _line(self, done: int, total: int) -> None:
        """A count line off a terminal, when due (module docstring)."""
        now = time.perf_counter()
        tenth = 10 * done // total if total else 0
        if now - self.t0 < FIRST_S or (tenth <= self.tenth and now - self.t_line < LINE_S):
            return
        self.t_line, self.tenth = now, tenth
        share = f" ({100 * done / total:.0f} %)" if total else ""
        print(f"metrostand {self.command}: {now - self.t0:.0f} s: {self.label} {done}/{total}{share}", file=sys.stderr, flush=True)
