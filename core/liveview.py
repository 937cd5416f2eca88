"""Live view of a run with rerun-sdk (imported lazily; off unless ``--rerun`` asks for it).

Entities, on the ``stand_time`` timeline (seconds of the stand clock) and the ``point`` sequence:

- ``stage/<device>/<axis>``: commanded and reported stage angles (deg), scalars;
- ``sensor/fov<id>/spot``: the point's mean star centroid on FOV ``id``'s image plane (px), points2d;
- ``sensor/fov<id>/image``: the FOV's image frame (a box of the detector size);
- ``analysis/<name>/fov<id>/residuals``: per-point residual arrows (px, scaled by ``residual_scale``)
  at the point's centroid, and ``analysis/<name>/residual_px`` their magnitude per point, once an
  analysis returns ``point_residuals: [{seq, fov, du_px, dv_px}, ...]``.
"""
from __future__ import annotations

from typing import Any


class LiveView:
    """Sends a run to rerun. ``target``: ``spawn``, ``serve``, ``save:PATH`` or ``memory`` (tests)."""

    def __init__(self, target: str, image_size_px: tuple[int, int] = (2048, 2048), residual_scale: float = 1000.0):
        import rerun as rr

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
        elif target == "memory":
            self.memory = self.rec.memory_recording()
        else:
            raise ValueError(f"--rerun: expected spawn, serve or save:PATH, got {target!r}")
        self.image_size_px = image_size_px
        self.residual_scale = residual_scale
        self._fovs: set[Any] = set()
        self._uv: dict[int, tuple[Any, Any]] = {}

    def _time(self, t_s: float, seq: int | None = None) -> None:
        self.rec.set_time("stand_time", duration=t_s)
        if seq is not None:
            self.rec.set_time("point", sequence=seq)

    def stage(self, t_s: float, device: str, targets: dict[str, float]) -> None:
        self._time(t_s)
        for axis, angle in targets.items():
            self.rec.log(f"stage/{device}/{axis}/commanded", self.rr.Scalars(angle))

    def point(self, p: Any) -> None:
        rr = self.rr
        self._time(p.t_end_s, p.seq)
        for axis, angle in p.angles_deg.items():
            self.rec.log(f"stage/reported/{axis}", rr.Scalars(angle))
        uv = p.uv()
        if p.fov not in self._fovs:
            self._fovs.add(p.fov)
            w, h = self.image_size_px
            self.rec.log(f"sensor/fov{p.fov}/image", rr.Boxes2D(mins=[0, 0], sizes=[w, h]), static=True)
        if len(uv):
            mean = uv.mean(axis=0)
            self._uv[p.seq] = (mean[0], mean[1])
            self.rec.log(f"sensor/fov{p.fov}/spot", rr.Points2D([mean], radii=4.0, labels=[f"{p.role} {p.index}"]))

    def analysis(self, name: str, result: dict[str, Any], points: list[Any]) -> None:
        rr = self.rr
        res = result.get("point_residuals") or []
        by_fov: dict[Any, list[dict[str, Any]]] = {}
        for r in res:
            by_fov.setdefault(r["fov"], []).append(r)
        for fov, rows in by_fov.items():
            origins = [self._uv.get(r["seq"], (0.0, 0.0)) for r in rows]
            vectors = [(r["du_px"] * self.residual_scale, r["dv_px"] * self.residual_scale) for r in rows]
            self.rec.log(f"analysis/{name}/fov{fov}/residuals", rr.Arrows2D(vectors=vectors, origins=origins), static=True)
        for r in res:
            self.rec.set_time("point", sequence=r["seq"])
            self.rec.log(f"analysis/{name}/residual_px", rr.Scalars((r["du_px"] ** 2 + r["dv_px"] ** 2) ** 0.5))

    def close(self) -> None:
        self.rec.flush()
