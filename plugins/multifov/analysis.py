"""The ``multifov_calibration`` analysis: a run's point records → the multifov-calibration/1 document.

``ctx.args`` (the procedure step's ``args``) may hold ``effects`` (``[{id, ...settings}]``, fitted in
stage 2), ``fixed`` (parameter keys held at their start values), ``loss`` and ``report`` (write the
report's plots and summary into ``<out_dir>/calibration_report``). The document carries its ``checks``
(:mod:`.checks`, as ``metrostand calibrate``'s), which ``metrostand run`` prints at the end (:func:`checked`).
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

from .checks import check, headline, passed_line
from .dataset import dataset_from_run
from .estimator import calibrate
from .simulate import build_effects


def run(points: list[Any], ctx: Any) -> dict[str, Any]:
    args = ctx.args or {}
    ds = dataset_from_run(points, ctx, "multifov_calibration")
    result = calibrate(ds, build_effects(args.get("effects", [])), fixed=args.get("fixed", ()),
                       loss=args.get("loss", "linear"))
    doc = result.to_json_dict()
    doc["checks"] = check(result, ds)  # as calibrate's document: run prints what they found (:func:`checked`)
    if args.get("report") and ctx.out_dir is not None:
        from .report import write_report

        write_report(result, Path(ctx.out_dir) / "calibration_report", ds)
    return doc


def checked(doc: dict[str, Any], source: str) -> tuple[bool, str] | None:
    """``(passed, line)`` of a calibration document's checks (None when it has none): the SUSPECT line ``calibrate``
    prints (its ``diagnose`` command on ``source``), else what the checks found."""
    if "checks" not in doc:
        return None
    flagged = headline(doc["checks"], source)
    return (False, flagged) if flagged else (True, f"checks passed: {passed_line(doc['checks'])}")

