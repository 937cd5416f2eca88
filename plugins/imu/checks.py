"""Sanity checks of an IMU calibration, the star sensor's (:mod:`metrostand.plugins.multifov.checks`) on the IMU's
rows: is each triad's χ²/dof inside its band, does any sample stand out as a gross outlier.

Each is built to flag clean data (the base model right, white noise of the σ the fit uses) at most once in a
thousand data sets (:data:`~metrostand.plugins.multifov.checks.FALSE_ALARM`):

- **χ²/dof band**, per triad: the central 99.9 % interval of χ²(dof)/dof for that triad's dof. χ² is in units
  of the per-sample white noise divided by √n per averaged row, the noise being the descriptor's (``noise``) or,
  without it, the measured scatter within the static segments (:meth:`.dataset.ImuDataset.sigma`), so the band
  compares the rows' misfit with the noise the data show. A triad with no dof (as many parameters as rows)
  cannot be checked and says so. Above the band: the model misses something (hand-held faces off their
  nominal axes, an unmodelled effect, a drifting bias); below it: the stated noise is too large.
- **gross outliers**: the per-sample χ² of the 6 outputs against the fitted model (:func:`.diagnose.sample_chi2`:
  statics and table rates, robustly scaled), against Bonferroni's bound for 0.1 % over the samples judged.
- **scales**: each fitted scale factor against its nominal (imu.md §3: 1 for SI outputs, the data set's
  ``nominal`` for counts); one beyond :data:`SCALE_BOUND` means the inputs contradict the data, not a sensor.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from metrostand.plugins.multifov.checks import FALSE_ALARM, LISTED, NAMED, chi2_phrase, chi2_result

from .calibrate import ImuFit
from .dataset import ImuDataset

TRIADS = ("acc", "gyr")
SCALE_BOUND = 0.2  # |s / nominal − 1| above it is not a sensor's scale error (MEMS data sheets state a few %, the
# worst grades 10 %) but wrong inputs: a unit off by a factor (deg/s as rad/s: 0.017; counts as SI: ~57), a sample
# rate off by a factor (the turns' scale moves with it), a position swapped with its opposite (the scale's sign)
SCALE_CAUSES = ("the units (the descriptor's sensor.units, import --units), the sample rate (sample_rate_hz, "
                "import --sample-rate-hz), or positions swapped with their opposites (x_p/x_a ... in the sections)")


def _chi2_check(res: ImuFit, t: int) -> dict[str, Any]:
    dof = int(res.dof[t])
    if dof < 1:
        return {"checked": False, "ok": True, "reason": f"no dof ({TRIADS[t]}: as many parameters as rows)"}
    return chi2_result(float(res.chi2[t]), dof,
                       "descriptor noise" if res.known_sigma else "static scatter (no noise in the descriptor)")


def _outlier_check(ds: ImuDataset, res: ImuFit, effects: list[Any]) -> dict[str, Any]:
    from scipy.stats import chi2

    from .diagnose import ImuProblem, Stage, sample_chi2

    d, idx = sample_chi2(ImuProblem(ds), Stage(list(effects), res))
    bound = float(chi2.isf(FALSE_ALARM / max(len(d), 1), 6))
    worst = np.argsort(-d, kind="stable")[:LISTED]
    samples = [{"sample": int(idx[i]), "segment": str(ds.segment[idx[i]]), "t_s": float(ds.t_s[idx[i]]), "chi2": float(d[i])}
               for i in worst]
    count = int(np.sum(d > bound))
    return {"ok": not count, "count": count, "judged": int(len(d)), "threshold_chi2": bound, "samples": samples}


def _scale_check(ds: ImuDataset, res: ImuFit) -> dict[str, Any]:
    nominal = ds.nominal_scales
    far = []
    for t, triad in enumerate(TRIADS):
        for a, axis in enumerate("xyz"):
            key = f"{triad}.s_{axis}"
            value = float(res.p[res.keys.index(key)])
            if not abs(value / nominal[t, a] - 1.0) <= SCALE_BOUND:
                far.append({"parameter": key, "value": value, "nominal": float(nominal[t, a])})
    return {"ok": not far, "bound": SCALE_BOUND, "far": far}


def check(ds: ImuDataset, res: ImuFit, effects: list[Any] = ()) -> dict[str, Any]:
    """The ``checks`` block of an ``imu-calibration/1`` document: ``ok``, ``chi2`` per triad, ``outliers`` and
    ``scales``."""
    chi = {t: _chi2_check(res, i) for i, t in enumerate(TRIADS)}
    out = _outlier_check(ds, res, list(effects))
    scales = _scale_check(ds, res)
    return {"ok": all(c["ok"] for c in chi.values()) and out["ok"] and scales["ok"], "chi2": chi, "outliers": out,
            "scales": scales}


def headline(checks: dict[str, Any], data: str) -> str | None:
    """The first line of ``calibrate``'s output for a flagged result (None when every check passes)."""
    if checks["ok"]:
        return None
    return (f"SUSPECT RESULT: {'; '.join(findings(checks))} — check those segments, then run "
            f"`metrostand diagnose {data} --json DIAGNOSIS.json`")


def findings(checks: dict[str, Any]) -> list[str]:
    """What each failed check of a ``checks`` block found, one phrase a check (empty when every check passes)."""
    sc = checks.get("scales", {"ok": True})  # a document written before the scale check has none
    parts = [] if sc["ok"] else [
        ", ".join(f"{f['parameter']} {f['value']:.4g} (nominal {f['nominal']:.4g})" for f in sc["far"])
        + f" far from the nominal scale (|s/nominal − 1| > {sc['bound']:g}): check {SCALE_CAUSES}"]
    parts += [f"{t} {chi2_phrase(c, 'the stated noise is too large')}" for t, c in checks["chi2"].items() if not c["ok"]]
    o = checks["outliers"]
    if not o["ok"]:
        named = "; ".join(f"sample {s['sample']} ({s['segment']}, t {s['t_s']:.3f} s) χ² {s['chi2']:.1f}"
                          for s in o["samples"][:NAMED])
        parts.append(f"{o['count']} sample{'s' * (o['count'] > 1)} beyond χ² {o['threshold_chi2']:.1f} (6 outputs): {named}")
    return parts
