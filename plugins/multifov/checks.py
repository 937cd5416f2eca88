"""Sanity checks of a calibration: is χ²/dof inside its band, does any frame stand out as a gross outlier.

Both checks are built to flag clean data (the model right, Gaussian centroid noise of the stated σ)
at most once in a thousand data sets, so that a flag means "look at the data", not "noise":

- **χ²/dof band**: the central 99.9 % interval of χ²(dof)/dof for the stage-2 fit's dof. χ² is in units
  of the stated centroid σ (descriptor ``centroid_sigma_px``, divided by √frames per point); without a
  stated σ, in units of the frames' own scatter about their point means (pooled); with neither (one
  frame per point, no σ) the check cannot be made and says so. Above the band: the model misses
  something (an unmodelled effect, an outlier, swapped or wrong columns); below it: the stated σ is
  too large.
- **optics**: each FOV's fitted focal length against its nominal ``f_mm``; beyond ``F_TOLERANCE`` (20 %) the
  nominal optics are implausible for the data (the data fix f in pixels, f / pixel pitch: a pitch typed in µm
  as mm gives a fitted f 1000 times its nominal).
- **gross outliers**: every frame's residual (its centroid minus the fitted model's prediction for its
  point, u and v separately) in units of the single-frame spread, the larger of the stated (or
  scatter) σ and the residuals' own robust spread (1.4826 × median |residual|), so that a smooth model
  error that widens all residuals is the χ² check's finding and only frames that stand out from the
  rest are outliers. The threshold ``t`` is Bonferroni's for 0.1 % over all 2 × frames values of a
  Gaussian: ``P(|z| > t) = 0.001 / (2 n_frames)``; 5.1σ for 1215 frames, 5.8σ for 98 010.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from .calibration import CalibrationResult
    from .dataset import Dataset

FALSE_ALARM = 1e-3  # probability that clean data fail a check (each check), see the module docstring
MAD_TO_SIGMA = 1.4826  # σ of a Gaussian per median absolute deviation
LISTED = 20  # frames with the largest residuals written into the document (worst first); the count of outliers is complete
NAMED = 3  # outlier frames named in the first line of the output
F_TOLERANCE = 0.2  # |fitted f / nominal f − 1| beyond which the optics check fails


def chi2_band(dof: int, prob: float = 1.0 - FALSE_ALARM) -> tuple[float, float]:
    """Central ``prob`` interval of χ²(dof)/dof (χ² quantiles as 2 P⁻¹(dof/2, q), P the regularised lower incomplete
    gamma function: scipy.special, which the fit has loaded, not scipy.stats, which would add ~0.5 s to every run)."""
    from scipy.special import gammaincinv

    lo, hi = 2.0 * gammaincinv(dof / 2.0, [(1.0 - prob) / 2, (1.0 + prob) / 2])
    return float(lo / dof), float(hi / dof)


def outlier_threshold(n_frames: int) -> float:
    """|z| beyond which any of 2 × n_frames Gaussian values lies with probability :data:`FALSE_ALARM`."""
    from scipy.special import ndtri

    return float(-ndtri(FALSE_ALARM / (2 * 2 * max(n_frames, 1))))


def _chi2_check(res: CalibrationResult, ds: Dataset, n_per_point: np.ndarray) -> dict[str, Any]:
    fit = res.stage2
    if res.obs.sigma_px is not None:
        chi2, source = fit.chi2, "stated centroid_sigma_px"
    else:
        s = ds.frame_sigma()
        if s is None or s <= 0:
            return {"checked": False, "ok": True,
                    "reason": "no stated centroid_sigma_px and one frame per point: nothing to compare χ² with"}
        cal = ~res.obs.test if res.obs.test.any() else np.ones(len(res.obs), bool)  # the rows the fit used
        r = fit.residuals_px
        chi2 = float(np.sum(r * r * (n_per_point[cal] / s**2)[:, None]))
        source = f"frame scatter {s:.4g} px (no stated centroid_sigma_px)"
    return chi2_result(chi2, fit.dof, source)


def chi2_result(chi2: float, dof: int, source: str) -> dict[str, Any]:
    """A checked ``chi2`` block: χ²/dof of ``chi2`` on ``dof`` (≥ 1) against its :func:`chi2_band`, χ² in units of
    the σ ``source`` names."""
    lo, hi = chi2_band(dof)
    value = chi2 / dof
    return {"checked": True, "ok": bool(lo <= value <= hi), "chi2_dof": value, "band": [lo, hi], "dof": dof,
            "probability": 1.0 - FALSE_ALARM, "sigma_from": source}


def _outlier_check(res: CalibrationResult, ds: Dataset, inv: np.ndarray) -> dict[str, Any]:
    fr = ds.frames
    pred, _ = res.model.predict(res.p, res.obs)
    r = fr.uv_px - pred[inv]  # (n_frames, 2) px
    stated = ds.centroid_sigma_px or ds.frame_sigma() or 0.0
    robust = MAD_TO_SIGMA * float(np.median(np.abs(r)))
    spread = max(stated, robust)
    t = outlier_threshold(len(fr))
    z = np.abs(r).max(axis=1) / spread if spread > 0 else np.zeros(len(fr))
    worst = np.argsort(-z, kind="stable")[:LISTED]
    rows = ds.csv_lines(worst)
    frames = [{"fov": int(fr.fov[i]), "point": int(fr.point[i]), "frame": int(fr.frame[i]),
               "role": "test" if fr.test[i] else "cal", "du_px": float(r[i, 0]), "dv_px": float(r[i, 1]),
               "z": float(z[i]), **({"line": int(ln)} if ln is not None else {})} for i, ln in zip(worst, rows)]
    count = int(np.sum(z > t))
    return {"ok": not count, "count": count, "threshold_sigma": t, "spread_px": spread,
            "spread_from": "robust spread of the residuals" if robust > stated else "stated or scatter σ",
            "frames": frames}


def _optics_check(res: CalibrationResult) -> dict[str, Any]:
    """Each FOV's fitted f against its nominal f (mm), off by more than ``F_TOLERANCE``: ``fovs`` {id: ratio}."""
    li = res.model.layout.index
    ratios = {str(fid): float(res.p[li[f"f[{fid}]"]] / nom["f"]) for fid, nom in res.nominal.items() if nom.get("f")}
    off = {fid: r for fid, r in ratios.items() if abs(r - 1.0) > F_TOLERANCE}
    return {"ok": not off, "tolerance": F_TOLERANCE, "ratios": ratios, "off": off}


def check(res: CalibrationResult, ds: Dataset) -> dict[str, Any]:
    """The ``checks`` block of a calibration document: ``ok``, ``chi2``, ``outliers`` and ``optics`` (the module
    docstring)."""
    first, inv = ds.point_index()
    n = np.bincount(inv).astype(float)
    out = {"chi2": _chi2_check(res, ds, n), "outliers": _outlier_check(res, ds, inv), "optics": _optics_check(res)}
    return {"ok": all(c["ok"] for c in out.values()), **out, "observations": str(ds.observations) if ds.observations else None}


def optics_phrase(optics: dict[str, Any]) -> str:
    """What a failed optics check found, with its likely cause."""
    worst = max(optics["off"].values(), key=lambda r: abs(math.log(r)))
    fovs = ", ".join(f"f[{fid}] {r:.4g} × nominal" for fid, r in optics["off"].items())
    cause = ("the stand's pixel_pitch_mm in µm instead of mm?" if 300 < worst < 3000 else
             "pixel_pitch_mm in mm instead of µm?" if 1 / 3000 < worst < 1 / 300 else
             "the nominal f_mm or pixel_pitch_mm of the stand is wrong?")
    return f"fitted focal length far from its nominal ({fovs}; beyond ±{100 * optics['tolerance']:.0f} %): {cause}"


def _num(x: float) -> str:
    return f"{x:.3f}" if x < 1000 else f"{x:.0f}"


def _where(f: dict[str, Any], csv: str | None) -> str:
    at = f" ({Path(csv).name} line {f['line']})" if csv and "line" in f else ""
    return f"FOV {f['fov']} point {f['point']} frame {f['frame']}{at} {np.hypot(f['du_px'], f['dv_px']):.3g} px = {f['z']:.1f}σ"


def chi2_phrase(c: dict[str, Any], below: str) -> str:
    """What a failed χ² check (a ``chi2`` block with ``chi2_dof``, ``band``, ``dof``) found; ``below``: what a χ²/dof
    under the band means."""
    lo, hi = c["band"]
    side = ("above: the model does not describe the data (an unmodelled effect, outliers, wrong columns?)"
            if c["chi2_dof"] > hi else f"below: {below}")
    return f"χ²/dof {_num(c['chi2_dof'])} outside its 99.9 % band {lo:.3f}–{hi:.3f} (dof {c['dof']}), {side}"


def headline(checks: dict[str, Any], data: str | Path) -> str | None:
    """The first line of ``calibrate``'s output for a flagged result (None when both checks pass):
    what is off, the rows to look at (frames, with their line in the observations CSV) and the
    ``diagnose`` command to run on ``data``."""
    if checks["ok"]:
        return None
    parts = findings(checks)
    o = checks["outliers"]
    if o["ok"]:
        parts.append(f"largest residuals: {_named(checks)}")
    return (f"SUSPECT RESULT: {'; '.join(parts)} — check those rows, then run "
            f"`metrostand diagnose {data} --json DIAGNOSIS.json`")


def _named(checks: dict[str, Any]) -> str:
    o = checks["outliers"]
    return "; ".join(_where(f, checks.get("observations")) for f in o["frames"][:min(NAMED, o["count"] or NAMED)])


def findings(checks: dict[str, Any]) -> list[str]:
    """What each failed check of a ``checks`` block found, one phrase a check (empty when both pass)."""
    parts = []
    c = checks["chi2"]
    if not c["ok"]:
        parts.append(chi2_phrase(c, "the stated centroid σ is too large"))
    o = checks["outliers"]
    if not o["ok"]:
        more = f"; {o['count'] - NAMED} more (the worst {LISTED} in the JSON's checks.outliers)" if o["count"] > NAMED else ""
        parts.append(f"{o['count']} frame{'s' * (o['count'] > 1)} beyond {o['threshold_sigma']:.1f}σ "
                     f"(σ {o['spread_px']:.3g} px): {_named(checks)}{more}")
    if not checks.get("optics", {"ok": True})["ok"]:  # documents written before the optics check have none
        parts.append(optics_phrase(checks["optics"]))
    return parts


def passed_line(checks: dict[str, Any]) -> str:
    """What the checks found when they pass (for the report)."""
    c, o = checks["chi2"], checks["outliers"]
    chi2 = (f"χ²/dof {_num(c['chi2_dof'])} inside its 99.9 % band {c['band'][0]:.3f}–{c['band'][1]:.3f} (dof {c['dof']})"
            if c["checked"] else f"χ²/dof not checked ({c['reason']})")
    return f"{chi2}; no frame beyond {o['threshold_sigma']:.1f}σ (σ {o['spread_px']:.3g} px)"
