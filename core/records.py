"""Point records: one settled stage position with its capture, the unit of checkpoint, resume and replay.

A :class:`PointRecord` is what analyses (``Analysis.run(points, ctx)``) receive and what the run log
stores on ``/run/point``. Angles are the stage's reported angles in degrees, read after settling;
readings are the sensors' :class:`~metrostand.readings.Reading` blocks, in capture order, each
naming its device; ``tags`` are free labels the procedure's steps put on the point (``role``: ``cal``
or ``test``; ``index``: its number among the points of the same other tags; plugins add their own).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from .readings import Reading, samples

CORE_FIELDS = ("seq", "angles_deg", "commanded_deg", "step_path", "t_end_s", "state")


@dataclass
class PointRecord:
    """One point: ``seq`` numbers the points of a run from 0 in execution order; ``angles_deg`` maps axis
    name to the reported angle, ``commanded_deg`` the commanded targets; ``state`` holds the devices'
    snapshots at the end of the point (used by resume)."""

    seq: int
    tags: dict[str, Any]
    angles_deg: dict[str, float]
    readings: list[Reading] = field(default_factory=list)
    commanded_deg: dict[str, float] = field(default_factory=dict)
    step_path: str = ""
    t_end_s: float = 0.0
    state: dict[str, Any] = field(default_factory=dict)

    @property
    def role(self) -> str:
        """``cal`` (default) or ``test``."""
        return self.tags.get("role", "cal")

    @property
    def index(self) -> int:
        return self.tags.get("index", self.seq)

    def samples(self, channel: str, device: str | None = None) -> Any:
        """Every sample of ``channel`` (of ``device``, default: any) in capture order (see :func:`readings.samples`)."""
        return samples([r for r in self.readings if device is None or r.device == device], channel)

    def to_json(self) -> dict[str, Any]:
        """The ``/run/point`` record: everything but the readings, which the run log holds on the sensors' topics."""
        return {"seq": self.seq, "tags": self.tags, "angles_deg": self.angles_deg, "commanded_deg": self.commanded_deg,
                "step_path": self.step_path, "t_end_s": self.t_end_s, "state": self.state}

    @classmethod
    def from_json(cls, d: dict[str, Any], readings: list[Reading] | None = None) -> PointRecord:
        """From a ``/run/point`` record; one written before tags (point fields beside the core ones) gets those as tags."""
        tags = d["tags"] if "tags" in d else {k: v for k, v in d.items() if k not in CORE_FIELDS and k != "frames"}
        return cls(seq=d["seq"], tags=tags, angles_deg=d["angles_deg"], readings=list(readings or []),
                   commanded_deg=d.get("commanded_deg", {}), step_path=d.get("step_path", ""),
                   t_end_s=d.get("t_end_s", 0.0), state=d.get("state", {}))


@dataclass
class AnalysisContext:
    """What ``Analysis.run(points, ctx)`` gets besides the points.

    ``stand``: the stand file as a dict; ``params``: the procedure's resolved parameters; ``out_dir``:
    where the analysis may write files; ``seed``: the run seed; ``args``: the analysis step's
    ``args``; ``nominal``: the stand's nominal section the analysis declares (``Analysis.nominal``);
    ``base_dir``: the folder relative file names in ``args`` resolve against (the procedure's); ``unit``: the unit
    under test (``serial``, where it came from, ``device``, ``identity``: :func:`metrostand.session.unit_under_test`).
    """

    stand: dict[str, Any]
    params: dict[str, Any]
    out_dir: Any
    seed: int
    args: dict[str, Any] = field(default_factory=dict)
    nominal: dict[str, Any] | None = None
    base_dir: Any = None
    unit: dict[str, Any] = field(default_factory=dict)

    def reference(self, key: str, fmt: str, analysis: str) -> tuple[dict[str, Any], dict[str, str]]:
        """The JSON document of format ``fmt`` named by ``args[key]`` (relative to ``base_dir``), as an acceptance
        analysis compares a run with it, and ``{path, sha256}`` to record which one; a UserError naming the file
        when it is missing, not JSON or of another format."""
        import hashlib
        from pathlib import Path

        from .errors import UserError, read_document

        if key not in self.args:
            raise UserError(f"{analysis} needs args.{key}: the {fmt} file to compare the run with")
        path = Path(self.args[key])
        path = path if path.is_absolute() else Path(self.base_dir or ".") / path
        doc, text = read_document(path, fmt, f"give args.{key} a {fmt} file, relative to the procedure")
        return doc, {"path": str(self.args[key]), "sha256": hashlib.sha256(text.encode("utf-8")).hexdigest()}

    def refuse_other_unit(self, serial: str, source: dict[str, str]) -> None:
        """A UserError (an analysis' ``check``: before anything moves) when ``serial``, the unit a reference document
        (``source``, from :meth:`reference`) is of, is not the unit under test's; either serial unknown: nothing."""
        from .errors import UserError

        ours = self.unit.get("serial") or ""
        if serial and ours and serial != ours:
            raise UserError(f"calibration {source['path']} is of unit {serial}, the unit under test is {ours} "
                            f"({self.unit.get('source') or 'its serial'})", file=source["path"],
                            hint="nothing moved: give args.calibration the calibration of this unit, or check which unit is on the stand")
__all__ = ["PointRecord", "AnalysisContext"]
