"""Plots and summary of a sky calibration (matplotlib, Agg backend, loaded on use)."""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np


def write_report(doc: dict[str, Any], fit, frames, directory: str | Path, diagnosis=None) -> list[Path]:
    """Residual vectors over the detector, pair-error histogram, summary.md (with the diagnosis: residuals
    before/after and against sub-pixel phase, candidates, cross-validation); returns the files written."""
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
    if diagnosis is not None:
        files += _diagnosis_plots(diagnosis, solved, out, plt)
        lines += diagnosis_lines(doc)
        lines += ["", *[f"![{p.stem}]({p.name})" for p in files if p.suffix == ".png"], ""]
    files.append(out / "summary.md")
    files[-1].write_text("\n".join(lines), encoding="utf-8")
    return files


def _diagnosis_plots(d, frames, out: Path, plt) -> list[Path]:
    fig, axes = plt.subplots(1, 2, figsize=(14, 5))
    w, h = d.baseline.camera.image_size_px
    for ax, stage, label in zip(axes, (d.baseline, d.extended), ("base model", "extended model")):
        for k, f in enumerate(frames):
            m, r = stage.fit.kept[k], stage.fit.residuals[k]
            ax.quiver(f.u[m], f.v[m], r[:, 0] * 200, r[:, 1] * 200, angles="xy", scale_units="xy", scale=1, width=0.002, color=f"C{k}")
        ax.set(xlim=(0, w), ylim=(h, 0), aspect="equal", title=f"{label}: residuals × 200, rms {stage.fit.residual_rms_px():.3f} px")
    fig.tight_layout()
    files = [out / "residuals_before_after.png"]
    fig.savefig(files[-1], dpi=100)
    plt.close(fig)
    fig, axes = plt.subplots(1, 2, figsize=(12, 4))
    for ax, c in zip(axes, (0, 1)):
        ph = np.concatenate([(np.column_stack([f.u[m], f.v[m]]) - r)[:, c] % 1.0
                             for f, m, r in zip(frames, d.baseline.fit.kept, d.baseline.fit.residuals)])
        res = np.concatenate([r[:, c] for r in d.baseline.fit.residuals])
        bins = np.linspace(0, 1, 11)
        idx = np.digitize(ph, bins) - 1
        ax.plot(ph, res, ".", ms=2, alpha=0.4)
        ax.plot(0.5 * (bins[1:] + bins[:-1]), [np.mean(res[idx == i]) for i in range(10)], "o-", color="k")
        ax.set(xlabel=f"sub-pixel phase of {'uv'[c]}", ylabel="base-model residual px", ylim=(-0.4, 0.4))
    fig.tight_layout()
    files.append(out / "residual_vs_subpixel_phase.png")
    fig.savefig(files[-1], dpi=100)
    plt.close(fig)
    return files


def diagnosis_lines(doc: dict[str, Any]) -> list[str]:
    """Markdown: causes, candidates, cross-validation, unobservable effects."""
    lines = ["", "## Diagnosis", "", f"χ²/dof against the centroid σ alone: {doc['chi2_test']['chi2_dof']:.2f} "
             f"(p = {doc['chi2_test']['p_value']:.2g}); σ0 = {doc['chi2_test']['sigma0_px']:.3f} px unexplained.", ""]
    for c in doc["causes"] or [{"effect": "none", "parameters": {}, "evidence": "the base model explains the data"}]:
        pars = ", ".join(f"{k} = {v['value']:.4g} ± {v['sigma']:.2g} {v.get('unit', '')}" for k, v in c["parameters"].items())
        lines.append(f"- **{c['effect']}** {pars} — {c['evidence']}")
    lines += ["", "| step | effect | dof | Δχ² | p adjusted | status | held-out pair rms ″ |", "|---|---|---|---|---|---|---|"]
    for c in doc["candidates"]:
        cv = c.get("heldout_pair_rms_arcsec")
        lines.append(f"| {c['step']} | {c['effect']} | {c['dof']} | {c['delta_chi2']:.1f} | {c['p_adjusted']:.2g} | {c['status']} | "
                     f"{f'{cv[0]:.3f} → {cv[1]:.3f}' if cv else '–'} |")
    cv = doc["cross_validation"]
    lines += ["", "| held-out frame | stars | base pair rms ″ | extended pair rms ″ | noise floor ″ | extended / floor | pairs |",
              "|---|---|---|---|---|---|---|"]
    for a, b in zip(cv["baseline"]["splits"], cv["extended"]["splits"]):
        lines.append(f"| {a['held_out']} | {b['stars']} | {a['pair_rms_arcsec']:.3f} | {b['pair_rms_arcsec']:.3f} | "
                     f"{b['noise_floor_pair_rms_arcsec']:.3f} | {b['pair_rms_arcsec'] / b['noise_floor_pair_rms_arcsec']:.3f} | {b['pairs']} |")
    e = cv["extended"]
    lines.append(f"| all | {e['stars']} | {cv['baseline']['pair_rms_arcsec']:.3f} | {e['pair_rms_arcsec']:.3f} | "
                 f"{e['noise_floor_pair_rms_arcsec']:.3f} | {e['to_noise_floor']:.3f} | {e['pairs']} |")
    lines += ["", "Noise floor: the pair RMS a perfect model would leave on the held-out stars, from each star's centroid σ alone."]
    lines += ["", "Not observable at their stated magnitude: " + (", ".join(doc["unobservable"]) or "none"), ""]
    for o in doc["observability"]:
        lines.append(f"- {o['effect']} at {o['stated']}: power {o['power_max']:.2f}, signature {o['signature_rms_px']:.4f} px → "
                     f"{o['unabsorbed_rms_px']:.4f} px unabsorbed; hidden pair-angle bias {o['hidden_bias']['pair_rms_arcsec']:.2f}″")
    return lines
