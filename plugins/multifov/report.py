"""The calibration report: PNG plots (residual vectors per FOV image, residual histograms, the track) and a summary."""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from .calibration import CalibrationResult


def write_report(res: CalibrationResult, directory: str | Path, dataset: Any = None,
                 doc: dict[str, Any] | None = None) -> list[Path]:
    """Write the plots and ``summary.md`` (from ``doc``, the result's JSON, made if not given) into ``directory``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    obs, model = res.obs, res.model
    uv, _ = model.predict(res.p, obs)
    r = obs.uv_px - uv
    ids = model.geometry.fov_ids
    w, h = model.geometry.image_size_px
    files = []

    fig, axes = plt.subplots(1, len(ids), figsize=(4.6 * len(ids), 4.6), squeeze=False)
    scale = 0.5 * w / max(float(np.percentile(np.hypot(*r.T), 99)), 1e-12) / 10
    for ax, fid in zip(axes[0], ids):
        sel = obs.fov == fid
        for test, color, label in ((False, "tab:blue", "cal"), (True, "tab:red", "test")):
            s = sel & (obs.test == test)
            if s.any():
                ax.quiver(obs.uv_px[s, 0], obs.uv_px[s, 1], r[s, 0] * scale, r[s, 1] * scale, color=color,
                          angles="xy", scale_units="xy", scale=1, width=0.003, label=label)
        ax.set_xlim(0, w)
        ax.set_ylim(h, 0)
        ax.set_aspect("equal")
        rms = float(np.sqrt(np.mean(r[sel & ~obs.test] ** 2)))
        ax.set_title(f"FOV {fid}: residuals ×{scale:.0f} (rms {rms:.4f} px)", fontsize=9)
        ax.set_xlabel("u (px)")
        ax.set_ylabel("v (px)")
        ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    files.append(_save(fig, d / "residual_vectors.png", plt))

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
    for ax, k, name in ((axes[0], 0, "u"), (axes[1], 1, "v")):
        for fid in ids:
            ax.hist(r[(obs.fov == fid) & ~obs.test, k], bins=40, histtype="step", label=f"FOV {fid}")
        ax.set_xlabel(f"residual {name} (px), calibration points")
        ax.set_ylabel("points")
        ax.legend(fontsize=7)
    fig.tight_layout()
    files.append(_save(fig, d / "residual_histograms.png", plt))

    fig, axes = plt.subplots(1, len(ids), figsize=(4.2 * len(ids), 4.0), squeeze=False)
    for ax, fid in zip(axes[0], ids):
        sel = obs.fov == fid
        order = np.argsort(obs.point[sel])
        a = obs.angles_deg[sel][order]
        ax.plot(a[:, 1], a[:, 0], "-", lw=0.5, color="0.6")
        t = obs.test[sel][order]
        ax.plot(a[~t, 1], a[~t, 0], ".", ms=2, color="tab:blue", label="cal")
        ax.plot(a[t, 1], a[t, 0], ".", ms=3, color="tab:red", label="test")
        ax.set_title(f"FOV {fid}: track (inner {a[0, 2]:.1f}°)", fontsize=9)
        ax.set_xlabel("middle (deg)")
        ax.set_ylabel("outer (deg)")
        ax.legend(fontsize=7)
    fig.tight_layout()
    files.append(_save(fig, d / "track.png", plt))

    (d / "summary.md").write_text(summary_markdown(doc or res.to_json_dict()), encoding="utf-8")
    files.append(d / "summary.md")
    return files


def _save(fig: Any, path: Path, plt: Any) -> Path:
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def linearity_line(lin: dict[str, Any]) -> str:
    """One line on how far the linearised σ hold (``metrics.linearity``), a warning when they do not."""
    lo, hi = lin["delta_chi2_at_1sigma"]
    text = f"Δχ²/s² at ±1σ along the covariance's axes {lo:.3f}–{hi:.3f} (1 for a linear model)"
    if lin["reliable"]:
        return f"- linearised σ: reliable, {text}"
    worst = ", ".join(f"{k} {v:+.2f}σ" for k, v in lin["worst_direction"].items())
    return (f"- **linearised σ NOT reliable**: {text}; worst along {worst}. The data determine these "
            "parameters too weakly for the covariance to describe their errors (widen the grid, add points).")


def _deg(e: dict[str, Any]) -> str:
    """An angle entry (``value``, ``sigma`` in rad) as ``value ± σ`` in degrees, both in the one unit."""
    return f"{np.rad2deg(e['value']):.6f} ± {np.rad2deg(e['sigma']):.2g}"


def summary_markdown(doc: dict[str, Any]) -> str:
    """A short Markdown summary of a multifov-calibration/1 document: angles in deg with their σ in deg (the document
    keeps rad, docs/spec-notes.md), angular-distance errors in rad and arcsec."""
    p, m = doc["parameters"], doc["metrics"]
    units = {"yaw": "deg", "pitch": "deg", "roll": "deg", "f": "mm", "x0": "px", "y0": "px"}
    lines = [f"# Calibration summary: {doc['dataset'].get('name', '')}", ""]
    if "checks" in doc:  # added by ``metrostand calibrate`` (.checks)
        from .checks import headline, passed_line

        flagged = headline(doc["checks"], doc["dataset"].get("path") or "DATASET")
        lines += [f"**{flagged}**" if flagged else f"- checks passed: {passed_line(doc['checks'])}", ""]
    lines += [
        f"- residual RMS {m['residual_rms_px']:.4f} px, χ²/dof {m['chi2_dof']:.3f} ({m['chi2_units']}), "
        f"{m['cal_points']} calibration and {m['test_points']} test points",
        f"- star α = {_deg(p['alpha'])} deg, β = {_deg(p['beta'])} deg",
        f"- solver: {', '.join(str(s['name']) + ' ' + str(s['iterations']) + ' it' for s in doc['solver']['stages'])}, "
        f"{doc['solver']['solve_seconds'] * 1e3:.1f} ms",
        linearity_line(m["linearity"]), "",
        "| FOV | " + " | ".join(f"{k} ({u})" for k, u in units.items()) + " | q1 | q2 | p1 | p2 |",
        "| --- |" + " --- |" * 10]
    for fid, e in p["fovs"].items():
        lines.append(f"| {fid} | " + " | ".join(_deg(e[k]) if units[k] == "deg" else f"{e[k]['value']:.6g} ± {e[k]['sigma']:.2g}"
                                                 for k in units) + " | "
                     + " | ".join(f"{e[k]['value']:.6g} ± {e[k]['sigma']:.2g}" for k in ("q1", "q2", "p1", "p2")) + " |")
    lines += ["", "| structure | yaw (deg) | pitch (deg) | roll (deg) |", "| --- | --- | --- | --- |"]
    for k, s in doc["structure"].items():
        e, sg = s["euler_deg"], s["euler_sigma_rad"]
        lines.append(f"| {k} | " + " | ".join(_deg({"value": np.deg2rad(e[a]), "sigma": sg[a]}) for a in ("yaw", "pitch", "roll")) + " |")
    lines += ["", "Angular-distance errors on the test points (docs/conventions.md §6):", ""]
    lines += [f"- {kind} FOV {k}: {v:.3e} rad ({np.rad2deg(v) * 3600:.3f} arcsec)"
              for kind, block in (("intra", m["intra_fov_rad"]), ("inter", m["inter_fov_rad"])) for k, v in block.items()]
    return "\n".join(lines) + "\n"
