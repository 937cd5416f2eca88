"""The multi-FOV plugin's live-view entities (rerun), on the view's ``stand_time`` and ``point`` timelines.

- ``sensor/fov<id>/spot``: the point's mean star centroid on FOV ``id``'s image plane (px), points2d;
- ``sensor/fov<id>/image``: the FOV's image frame (a box of the detector size);
- ``analysis/<name>/fov<id>/residuals``: per-point residual arrows (px, scaled by ``residual_scale``)
  at the point's centroid, and ``analysis/<name>/residual_px`` their magnitude per point, once an
  analysis returns ``point_residuals: [{seq, fov, du_px, dv_px}, ...]``.
"""
from __future__ import annotations

from typing import Any

from .spots import fov_of, point_uv


class FovView:
    def __init__(self, image_size_px: tuple[int, int] = (2048, 2048), residual_scale: float = 1000.0):
        self.image_size_px = image_size_px
        self.residual_scale = residual_scale
        self._fovs: set[Any] = set()
        self._uv: dict[int, tuple[float, float]] = {}

    def point(self, view: Any, p: Any) -> None:
        fov = fov_of(p)
        uv = point_uv(p)
        if fov is None:
            return
        rr, rec = view.rr, view.rec
        if fov not in self._fovs:
            self._fovs.add(fov)
            w, h = self.image_size_px
            rec.log(f"sensor/fov{fov}/image", rr.Boxes2D(mins=[0, 0], sizes=[w, h]), static=True)
        if len(uv):
            mean = uv.mean(axis=0)
            self._uv[p.seq] = (float(mean[0]), float(mean[1]))
            rec.log(f"sensor/fov{fov}/spot", rr.Points2D([mean], radii=4.0, labels=[f"{p.role} {p.index}"]))

    def analysis(self, view: Any, name: str, result: dict[str, Any], points: list[Any]) -> None:
        rr, rec = view.rr, view.rec
        res = result.get("point_residuals") or []
        by_fov: dict[Any, list[dict[str, Any]]] = {}
        for r in res:
            by_fov.setdefault(r["fov"], []).append(r)
        for fov, rows in by_fov.items():
            origins = [self._uv.get(r["seq"], (0.0, 0.0)) for r in rows]
            vectors = [(r["du_px"] * self.residual_scale, r["dv_px"] * self.residual_scale) for r in rows]
            rec.log(f"analysis/{name}/fov{fov}/residuals", rr.Arrows2D(vectors=vectors, origins=origins), static=True)
        for r in res:
            rec.set_time("point", sequence=r["seq"])
            rec.log(f"analysis/{name}/residual_px", rr.Scalars((r["du_px"] ** 2 + r["dv_px"] ** 2) ** 0.5))
