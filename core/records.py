"""Point records: one settled stage position with its capture, the unit of checkpoint, resume and replay.

A :class:`PointRecord` is what analyses (``Analysis.run(points, ctx)``) receive and what the run log
stores on ``/run/point``. Angles are the stage's reported angles in degrees, read after settling; frame
times are seconds of the stand's clock; centroids are pixels.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .devices import Frame, Spot


@dataclass
class PointRecord:
    """One calibration (``role="cal"``) or test (``role="test"``) point.

    ``seq`` numbers the points of a run from 0 in execution order; ``index`` numbers them within
    their FOV (the ``point`` column of a ``multifov-dataset/1`` CSV). ``angles_deg`` maps axis name
    (``outer``, ``middle``, ``inner``) to the reported angle; ``commanded_deg`` the commanded targets.
    ``state`` holds the devices' snapshots at the end of the point (used by resume).
    """

    seq: int
    fov: int | None
    index: int
    role: str
    angles_deg: dict[str, float]
    frames: list[Frame] = field(default_factory=list)
    commanded_deg: dict[str, float] = field(default_factory=dict)
    step_path: str = ""
    t_end_s: float = 0.0
    state: dict[str, Any] = field(default_factory=dict)

    def uv(self, fov: int | None = None) -> np.ndarray:
        """Centroids ``(n, 2)`` (px) of every spot of FOV ``fov`` (default: the point's FOV), frame order."""
        want = self.fov if fov is None else fov
        uv = [(s.u_px, s.v_px) for fr in self.frames for s in fr.spots if s.fov == want]
        return np.asarray(uv, dtype=float).reshape(-1, 2)

    def to_json(self) -> dict[str, Any]:
        """Compact JSON form: frames as parallel lists, spots per frame as ``[fov, u, v]`` rows."""
        return {
            "seq": self.seq, "fov": self.fov, "index": self.index, "role": self.role,
            "angles_deg": self.angles_deg, "commanded_deg": self.commanded_deg,
            "step_path": self.step_path, "t_end_s": self.t_end_s, "state": self.state,
            "frames": frames_to_json(self.frames),
        }

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> PointRecord:
        return cls(seq=d["seq"], fov=d["fov"], index=d["index"], role=d["role"],
                   angles_deg=d["angles_deg"], frames=frames_from_json(d["frames"]),
                   commanded_deg=d.get("commanded_deg", {}), step_path=d.get("step_path", ""),
                   t_end_s=d.get("t_end_s", 0.0), state=d.get("state", {}))


def frames_to_json(frames: list[Frame]) -> dict[str, Any]:
    """Frames as ``{t_s: [...], counter: [...], spots: [[[fov, u, v(, sigma)], ...], ...]}`` (images dropped)."""
    def spot(s: Spot) -> list:
        return [s.fov, s.u_px, s.v_px] if s.sigma_px is None else [s.fov, s.u_px, s.v_px, s.sigma_px]
    return {"t_s": [f.t_s for f in frames], "counter": [f.counter for f in frames],
            "spots": [[spot(s) for s in f.spots] for f in frames]}


def frames_from_json(d: dict[str, Any]) -> list[Frame]:
    return [Frame(t_s=t, counter=c, spots=[Spot(int(s[0]), s[1], s[2], s[3] if len(s) > 3 else None) for s in spots])
            for t, c, spots in zip(d["t_s"], d["counter"], d["spots"])]





@dataclass
class AnalysisContext:
    """What ``Analysis.run(points, ctx)`` gets besides the points.

    ``stand``: the stand file as a dict (``dataset_nominal`` is the nominal descriptor); ``params``:
    the procedure's resolved parameters; ``out_dir``: where the analysis may write files; ``seed``:
    the run seed; ``args``: the analysis step's ``args``.
    """

    stand: dict[str, Any]
    params: dict[str, Any]
    out_dir: Any
    seed: int
    args: dict[str, Any] = field(default_factory=dict)
__all__ = ["PointRecord", "AnalysisContext", "frames_to_json", "frames_from_json"]
