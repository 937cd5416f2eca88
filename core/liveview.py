"""Live view of a run with rerun-sdk (imported lazily; off unless ``--rerun`` asks for it).

Entities, on the ``stand_time`` timeline (seconds of the stand clock) and the ``point`` sequence,
made from the sensors' descriptions whatever the sensor:

- ``stage/<device>/<axis>/commanded`` and ``stage/reported/<axis>``: stage angles (deg), scalars;
- ``sensor/<device>/<channel>[/<column>]``: every sample of a fixed-shape channel of at most
  :data:`MAX_SCALARS` values, scalars at the sample times (column names from the description, else
  the flat index);
- ``sensor/<device>/<channel>/rows``: the row count per sample of a ragged channel;
- ``verdict/<measurement>``: each judged measurement as a text log entry, level ``ERROR`` when it failed or
  could not be made (``WARN`` skipped, ``INFO`` passed), and ``verdict/<measurement>/value`` its scalar value;
  ``verdict/run``: the run's verdict at its end (level ``ERROR`` unless it passed).

Plugins add their own entities through ``metrostand_live_renderers`` (a sensor plugin draws its data
in its own geometry, and an analysis' residuals there): each renderer object gets
``point(view, record)`` and ``analysis(view, name, result, points)`` calls where it defines them.
"""
from __future__ import annotations

from typing import Any, Sequence

import numpy as np

MAX_SCALARS = 16
"""Channels with more values per sample (images, spectra) are not plotted as scalars."""


def check_target(target: str) -> str:
    """``target`` when it is one :class:`LiveView` takes (``spawn``, ``serve``, ``save:PATH``, ``memory``), else
    ``ValueError`` naming the accepted forms (``run --rerun`` checks it so before anything starts)."""
    if target in ("spawn", "serve", "memory") or (target.startswith("save:") and target[5:]):
        return target
    raise ValueError(f"expected spawn, serve or save:PATH, got {target!r}")


class LiveView:
    """Sends a run to rerun. ``target``: ``spawn``, ``serve``, ``save:PATH`` or ``memory`` (tests)."""

    def __init__(self, target: str):
        import rerun as rr

        check_target(target)

        self.rr = rr
        self.rec = rr.RecordingStream("metrostand")
        self.memory = None
        if target == "spawn":
            self.rec.spawn()
        elif target == "serve":
            # rerun >= 0.24: a gRPC server for the data plus the web viewer pointed at it
            rr.serve_web_viewer(open_browser=False, connect_to=self.rec.serve_grpc())
        elif target.startswith("save:"):
            self.rec.save(target[5:])
        else:  # memory
            self.memory = self.rec.memory_recording()
        self.renderers: list[Any] = []

    def bind(self, registry: Any) -> None:
        """Make the renderers the registry's plugins provide (the runner calls this once)."""
        self.renderers = [r.make() for r in registry.all("live_renderers").values()]

    def time(self, t_s: float, seq: int | None = None) -> None:
        self.rec.set_time("stand_time", duration=t_s)
        if seq is not None:
            self.rec.set_time("point", sequence=seq)

    def stage(self, t_s: float, device: str, targets: dict[str, float]) -> None:
        self.time(t_s)
        for axis, angle in targets.items():
            self.rec.log(f"stage/{device}/{axis}/commanded", self.rr.Scalars(angle))

    def readings(self, t_s: float, device: str, channels: Sequence[Any], readings: Sequence[Any]) -> None:
        """One capture: its samples as scalar series, from the channels' descriptions."""
        rr = self.rr
        if not readings:
            return
        times = rr.TimeColumn("stand_time", duration=np.concatenate([r.t_s for r in readings]))
        for c in channels:
            base = f"sensor/{device}/{c.name}"
            if c.ragged:
                rows = np.array([len(a) for r in readings for a in r.values[c.name]], dtype=np.float64)
                self.rec.send_columns(f"{base}/rows", indexes=[times], columns=rr.Scalars.columns(scalars=rows))
                continue
            size = int(np.prod(c.shape, dtype=np.int64))
            if size > MAX_SCALARS or not np.issubdtype(np.dtype(c.dtype), np.number):
                continue
            values = np.concatenate([r.values[c.name] for r in readings]).reshape(-1, size).astype(np.float64)
            names = list(c.columns) if c.columns and len(c.shape) == 1 else [str(k) for k in range(size)]
            for k in range(size):
                path = base if size == 1 and not c.shape else f"{base}/{names[k]}"
                self.rec.send_columns(path, indexes=[times], columns=rr.Scalars.columns(scalars=values[:, k]))

    def point(self, p: Any) -> None:
        self.time(p.t_end_s, p.seq)
        for axis, angle in p.angles_deg.items():
            self.rec.log(f"stage/reported/{axis}", self.rr.Scalars(angle))
        for r in self.renderers:
            if hasattr(r, "point"):
                r.point(self, p)

    def analysis(self, name: str, result: dict[str, Any], points: list[Any]) -> None:
        for r in self.renderers:
            if hasattr(r, "analysis"):
                r.analysis(self, name, result, points)

    def measurement(self, t_s: float, v: Any) -> None:
        """A judged measurement (:class:`metrostand.verdict.MeasurementVerdict`), failing ones marked ERROR."""
        self.time(t_s)
        self.rec.log(f"verdict/{v.name}", self.rr.TextLog(f"{v.outcome.upper()}: {v.message or v.name}",
                                                          level=_LEVEL[v.outcome]))
        if isinstance(v.value, (int, float)) and not isinstance(v.value, bool):
            self.rec.log(f"verdict/{v.name}/value", self.rr.Scalars(float(v.value)))

    def verdict(self, record: dict[str, Any]) -> None:
        """The run's verdict (a ``/verdict/run`` record)."""
        bad = [f"{m['name']}{m['worst']}" for m in record["measurements"] if m["outcome"] in ("fail", "error")]
        text = f"run {record['outcome'].upper()}" + (f": {', '.join(bad)}" if bad else "")
        self.rec.log("verdict/run", self.rr.TextLog(text, level="INFO" if record["outcome"] == "pass" else "ERROR"))

    def close(self) -> None:
        self.rec.flush()


_LEVEL = {"pass": "INFO", "skipped": "WARN", "fail": "ERROR", "error": "ERROR"}
