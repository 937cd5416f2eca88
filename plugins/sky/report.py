"""Plots and summary of a sky calibration (matplotlib, Agg backend, loaded on use)."""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from metrostand.output import with_unit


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
    if d.unexplained_px is not None:
        files.append(_unexplained_plot(d, frames, out, plt))
    return files


def _unexplained_plot(d, frames, out: Path, plt) -> Path:
    """The extended model's remaining structure that no catalogue effect explains (the worst failing residual
    test's fit to the residuals): over the image, and its RMS per frame."""
    var = d.result["unexplained"]["variable"]
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(14, 5), gridspec_kw={"width_ratios": [2, 1]})
    w, h = d.extended.camera.image_size_px
    i, rms = 0, []
    for k, (f, m, r) in enumerate(zip(frames, d.extended.fit.kept, d.extended.fit.residuals)):
        n = int(m.sum())
        s = d.unexplained_px[i: i + 2 * n].reshape(-1, 2)
        i += 2 * n
        uv = np.column_stack([f.u[m], f.v[m]]) - r
        ax.quiver(uv[:, 0], uv[:, 1], s[:, 0] * 2000, s[:, 1] * 2000, angles="xy", scale_units="xy", scale=1, width=0.002,
                  color=f"C{k}", label=f.name)
        rms.append(float(np.sqrt(np.mean(s**2))))
    ax.set(xlim=(0, w), ylim=(h, 0), aspect="equal", title=f"extended model: structure vs {var} × 2000 (unexplained)")
    bx.barh(range(len(rms)), rms, color=[f"C{k}" for k in range(len(rms))])
    bx.set(yticks=range(len(rms)), yticklabels=[f.name for f in frames], xlabel="structure RMS px per coordinate")
    bx.invert_yaxis()
    fig.tight_layout()
    path = out / "unexplained_structure.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def consistency_line(doc: dict[str, Any]) -> str:
    """The diagnosis' first line: whether the extended model is consistent with the centroid noise, and if not,
    what is left that no catalogue effect explains."""
    ext = doc["extended"]
    c2 = ext["centroid_chi2"]
    head = (f"χ²/dof {c2['chi2_dof']:.3f} against the centroid σ alone ({100 * (1 - doc['selection']['alpha']):g} % band "
            f"{c2['chi2_dof_band'][0]:.3f}–"
            f"{c2['chi2_dof_band'][1]:.3f})")
    if ext["consistent"]:
        return f"extended model consistent with the centroid noise: {head}"
    u = doc["unexplained"]
    left = [f"σ0 {u['sigma0_px']:.3f} px per star"] if u["sigma0_px"] > 0 else []
    failing = ext["failing_tests"]
    left += [f"residual structure vs {t['variable']} ({t['size_px']:.3g} px RMS, p = {t['p_value']:.2g})" for t in failing[:2]]
    more = f" and {len(failing) - 2} more residual tests (JSON extended.failing_tests)" if len(failing) > 2 else ""
    maybe = [c["effect"] for c in u.get("significant_not_confirmed", [])]
    tail = f"; significant but not confirmed on held-out frames: {', '.join(maybe)}" if maybe else ""
    return f"extended model NOT consistent with the centroid noise: {head}; unexplained: {', '.join(left)}{more}{tail}"


def diagnosis_lines(doc: dict[str, Any]) -> list[str]:
    """Markdown: the extended model's consistency, causes, its residual tests, candidates, cross-validation,
    unobservable effects."""
    lines = ["", "## Diagnosis", "", f"χ²/dof against the centroid σ alone: {doc['chi2_test']['chi2_dof']:.2f} "
             f"(p = {doc['chi2_test']['p_value']:.2g}); σ0 = {doc['chi2_test']['sigma0_px']:.3f} px unexplained.", ""]
    lines += [f"**{consistency_line(doc)}**", ""]
    for c in doc["causes"] or [{"effect": "none", "parameters": {}, "evidence": "the base model explains the data"}]:
        pars = ", ".join(f"{k} = " + with_unit(f"{v['value']:.4g} ± {v['sigma']:.2g}", v.get("unit")) for k, v in c["parameters"].items())
        tag = " (provisional: does not survive the joint refit)" if c.get("provisional") else ""
        lines.append(f"- **{c['effect']}**{tag} {pars} — {c['evidence']}")
    ext = doc["extended"]
    lines += ["", "Residual tests on the extended model (its Jacobian projected out; failing below α / number of tests):", "",
              "| variable | statistic | dof | p | structure px | |", "|---|---|---|---|---|---|"]
    failing = {t["variable"] for t in ext["failing_tests"]}
    for t in ext["residual_tests"]:
        lines.append(f"| {t['variable']} | {t['statistic']:.1f} | {t['dof']} | {t['p_value']:.2g} | {t['size_px']:.4f} | "
                     f"{'**fails**' if t['variable'] in failing else ''} |")
    u = doc.get("unexplained")
    if u and u.get("hidden_bias"):
        lines += ["", f"Absorbed by the model, the structure vs {u['variable']} would leave a pair-angle error of "
                  f"{u['hidden_bias']['pair_rms_arcsec']:.2f}″ RMS (unexplained_structure.png)."]
    for c in (u or {}).get("significant_not_confirmed", []):
        g = c["heldout_gain_arcsec"]
        lines.append(f"- {c['effect']} may explain a part of it: significant (Δχ² {c['delta_chi2']:.1f} at step {c['step']}) but its "
                     f"held-out gain {g[0]:.3f} ± {g[1]:.3f}″ is not above its jackknife error, so it is not named.")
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
