"""Plots and summary of a sky calibration (matplotlib, Agg backend, loaded on use)."""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np


def write_report(doc: dict[str, Any], fit, frames, directory: str | Path) -> list[Path]:
    """Residual vectors over the detector, pair-error histogram, summary.md; returns the files written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    solved = [f for f in frames if f.ok]
    fig, ax = plt.subplots(figsize=(8, 6))
    scale = 200.0
    for k, f in enumerate(solved):
        m = fit.kept[k]
        r = fit.residuals[k]
        ax.quiver(f.u[m], f.v[m], r[:, 0] * scale, r[:, 1] * scale, angles="xy", scale_units="xy", scale=1,
                  width=0.002, color=f"C{k}", label=f.name[:40])
    w, h = doc["camera"]["image_size_px"]
    ax.set(xlim=(0, w), ylim=(h, 0), aspect="equal", xlabel="u px", ylabel="v px",
           title=f"residuals × {scale:g} (rms {doc['fit']['residual_rms_px']:.3f} px per coordinate)")
    ax.legend(fontsize=6, loc="lower right")
    files = [out / "residuals.png"]
    fig.savefig(files[-1], dpi=120)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(6, 4))
    e = np.concatenate(fit.pair_errors_arcsec)
    ax.hist(e, bins=80)
    ax.set(xlabel="angular-distance error, arcsec", ylabel="pairs",
           title=f"{e.size} star pairs, rms {doc['fit']['pair_rms_arcsec']:.2f} arcsec")
    files.append(out / "pair_errors.png")
    fig.savefig(files[-1], dpi=120)
    plt.close(fig)

    lines = ["# Sky calibration", "", "| parameter | value | σ | unit |", "|---|---|---|---|"]
    for name, p in doc["camera"]["parameters"].items():
        lines.append(f"| {name} | {p['value']:.6g} | {p['sigma']:.2g} | {p['unit']} |")
    lines += ["", "| frame | matched | used | residual rms px | pair rms arcsec |", "|---|---|---|---|---|"]
    for f in doc["frames"]:
        lines.append(f"| {f['name']} | {f['matched']} | {f['used']} | {f['residual_rms_px']:.3f} | {f['pair_rms_arcsec']:.2f} |")
    for f in doc["excluded"]:
        lines.append(f"| {f['name']} | excluded: {f['status']} ({f['message']}) | | | |")
    fit_ = doc["fit"]
    lines += ["", f"σ0 (unexplained scatter) {fit_['sigma0_px']:.3f} px; χ²/dof {fit_['chi2_dof']:.2f} at dof {fit_['dof']}; "
              f"overall pair rms {fit_['pair_rms_arcsec']:.2f} arcsec.", ""]
    files.append(out / "summary.md")
    files[-1].write_text("\n".join(lines), encoding="utf-8")
    return files
