"""A designed track as a procedure file: per FOV ``select_fov``, then a ``track`` of its points (deg) with the
design's frames and settle, or its ``sweep`` lines (deg, deg/s; each frame its own point), a checkpoint; then the
multi-FOV calibration (as the paper's procedure does)."""
from __future__ import annotations

from typing import Any

from .labtime import AXES
from .sweeps import SweepCandidate, SweepLayout


def _point(p: Any) -> str:
    return "{" + ", ".join(f"{a}: {float(v):.6f}" for a, v in zip(AXES, p)) + "}"


def _sweeps(lay: SweepLayout, cand: SweepCandidate, fov: int) -> list[str]:
    """The ``sweep`` steps of a FOV's lines (full precision: the dry run's time is the design's to 1e-9)."""
    k = lay.fovs.index(fov)
    out = []
    for start, j, end in zip(lay.starts[k], lay.axis[k], lay.ends[k]):
        at = ", ".join(f"{a}: {float(start[i])!r}" for i, a in enumerate(AXES) if i != j)
        out.append(f"  - sweep: {{axis: {AXES[j]}, from_deg: {float(start[j])!r}, to_deg: {float(end)!r}, "
                   f"rate_deg_s: {abs(cand.rate_deg_s)!r}, at: {{{at}}}}}")
    return out


def procedure_yaml(lay: Any, cand: Any, name: str, description: str) -> str:
    """The procedure text (YAML) of a candidate's layout (a grid or allocation's points, or a raster's sweeps)."""
    out = [f"name: {name}", "description: >", *(f"  {line}" for line in description.splitlines()),
           "parameters:",
           "  result: {type: str, default: calibration.json, description: calibration result file}",
           "steps:", "  - light: {on: true, level: 1.0}"]
    for k, fid in enumerate(lay.fovs):
        out.append(f"  - select_fov: {{fov: {fid}}}")
        if isinstance(cand, SweepCandidate):
            out += _sweeps(lay, cand, fid)
        else:
            out += ["  - track:", f"      frames: {cand.frames}", f"      settle_s: {cand.settle_s:g}", "      points:"]
            out += [f"        - {_point(p)}" for p in lay.points[k]]
        out.append(f'  - checkpoint: {{label: "FOV {fid} done"}}')
    out += ["  - light: {on: false}", '  - analysis: {name: multifov_calibration, json: "${result}"}',
            "  - report: {title: multi-FOV calibration (designed track), path: report.md}"]
    return "\n".join(out) + "\n"
