"""``metrostand diagnose DATASET.yaml|RUN.mcap --json OUT.json [--report DIR]`` and the analysis behind it."""
from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from metrostand.errors import UserError
from metrostand.options import output_file, output_folder
from metrostand.plugins.diagnosis.selection import alpha_argument

FORMAT = "multifov-diagnosis/1"


def problem_from_dataset(ds: Any):
    """A diagnosis :class:`~.diagnose.Problem` from a ``multifov-dataset/1`` data set.

    The centroid σ comes from the descriptor, else from the scatter of the frames within each point.
    """
    import numpy as np

    from .diagnose import Problem

    sigma, source = ds.centroid_sigma_px, "descriptor"
    if not sigma:
        sigma, source = ds.frame_sigma(), "frame_scatter"
    if not sigma:
        raise UserError("no centroid_sigma_px and only one frame per point: the noise the χ² test needs is unknown",
                        file=ds.path or ds.name, hint="give centroid_sigma_px in the descriptor, or several frames per point")
    obs = ds.points()
    n = np.bincount(ds.point_index()[1]).astype(float)
    obs.sigma_px = sigma / np.sqrt(n)
    return Problem(ds.geometry(), obs, ds.nominal_values(), source, float(sigma), ds.name)


def run_diagnosis(ds: Any, report_dir: str | Path | None = None, alpha: float = 0.01) -> dict[str, Any]:
    """Diagnose a data set; the JSON document (and the report, when asked)."""
    from .diagnose import diagnose

    d = diagnose(problem_from_dataset(ds), alpha=alpha)
    d.result["source"] = str(ds.path) if ds.path else ds.name
    if report_dir is not None:
        from .report import write_report

        write_report(d, Path(report_dir))
    return d.result


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("data", help="data set descriptor (.yaml) or run log (.mcap); the analysis follows its format")
    p.add_argument("--json", type=output_file, required=True, help="write the diagnosis here (multifov-diagnosis/1, imu-diagnosis/1)")
    p.add_argument("--report", type=output_folder, help="write plots and a Markdown summary into this folder")
    p.add_argument("--alpha", type=alpha_argument, default=0.01, help="family-wise false-alarm level per step (default 0.01)")


def run(args: argparse.Namespace) -> int:
    from metrostand.formats import handler

    from metrostand.plugins.multifov.dataset import FORMAT as DATASET

    other = handler("diagnose", args.data, DATASET)  # another sensor type's data set (its format: line)
    if other is not None:
        return other(args)
    from metrostand.plugins.multifov.commands import warner
    from metrostand.plugins.multifov.dataset import load_any
    from metrostand.plugins.multifov.estimator import UndeterminedParametersError

    try:
        result = run_diagnosis(load_any(args.data, warn=warner("diagnose")), args.report, args.alpha)
    except UndeterminedParametersError as exc:
        raise exc.of(args.data) from None
    Path(args.json).write_text(json.dumps(result, indent=1, default=float), encoding="utf-8")
    for line in summary_lines(result):
        print(line)
    print(f"-> {args.json}")
    return 0


def summary_lines(result: dict[str, Any]) -> list[str]:
    """What the diagnosis found, first line first: whether the extended model is itself consistent with the
    noise, then the causes (provisional ones and period ambiguities marked), the unexplained and unobservable."""
    ext, lines = result["extended"], []
    band = f"{100 * (1 - result['selection']['alpha']):g} %"  # the band of the diagnosis' α
    if ext.get("consistent", True):
        lines.append(f"extended model consistent with the noise: χ²/dof {ext['chi2_dof']:.3f} "
                     f"({band} band {ext['chi2_dof_band'][0]:.3f}–{ext['chi2_dof_band'][1]:.3f})")
    else:
        u = result.get("unexplained") or {}
        where = (f"residual structure vs {u['variable']} ({u['structure_px']:.3g} px RMS) that no catalogue effect explains"
                 if u.get("variable") else "no residual test points at a variable (is the centroid σ right?)")
        lines.append(f"extended model NOT consistent with the noise: χ²/dof {ext['chi2_dof']:.3f} ({band} band "
                     f"{ext['chi2_dof_band'][0]:.3f}–{ext['chi2_dof_band'][1]:.3f}); unexplained: {where}")
    named = []
    for c in result["causes"]:
        tag = c["effect"]
        aliases = c["parameters"].get("period_deg", {}).get("aliases")
        if aliases:
            tag += f" (period ambiguous: {', '.join(f'{a:.4g}' for a in aliases)}°)"
        if c.get("provisional"):
            tag += " (provisional: does not survive the joint refit)"
        named.append(tag)
    lines.append(f"causes: {', '.join(named) or 'none'}; unobservable: {', '.join(result['unobservable']) or 'none'}")
    return lines


def analysis(points: list[Any], ctx: Any) -> dict[str, Any]:
    """The ``multifov_diagnosis`` analysis on a run's point records (``ctx.args``: ``alpha``, ``report``)."""
    from metrostand.plugins.multifov.dataset import dataset_from_run

    args = ctx.args or {}
    ds = dataset_from_run(points, ctx, "multifov_diagnosis")
    report = Path(ctx.out_dir) / "diagnosis_report" if args.get("report") and ctx.out_dir is not None else None
    return run_diagnosis(ds, report, float(args.get("alpha", 0.01)))
