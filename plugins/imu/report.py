"""The IMU calibration report: residuals per segment and axis, the Allan deviation, a Markdown summary."""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from .allan import allan_report, term_text
from .calibrate import ImuFit
from .dataset import ImuDataset


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_residuals(res: ImuFit, path: str | Path) -> Path:
    """Weighted residuals (r·√n/σ) of every row, per output axis, against the row's segment."""
    plt = _plt()
    labels = list(dict.fromkeys(res.rows.segment.tolist()))
    pos = {s: i for i, s in enumerate(labels)}
    x = np.array([pos[s] for s in res.rows.segment])
    w = np.sqrt(res.rows.n)[:, None] / np.repeat(res.sigma_sample, 3)[None, :]
    z = res.residuals * w
    fig, axes = plt.subplots(2, 3, figsize=(13, 6), sharex=True)
    for c, ax in enumerate(axes.ravel()):
        ok = np.isfinite(z[:, c])
        ax.plot(x[ok], z[ok, c], ".", ms=3)
        ax.axhline(0, color="k", lw=0.5)
        ax.set_title(("acc", "gyr")[c // 3] + "_" + "xyz"[c % 3])
        ax.set_ylabel("residual / σ of the mean")
    for ax in axes[1]:
        ax.set_xticks(range(len(labels)))
        ax.set_xticklabels(labels, rotation=90, fontsize=6)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def plot_allan(rep: dict[str, Any], path: str | Path) -> Path:
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for name, a in rep["axes"].items():
        ax = axes[0 if name.startswith("acc") else 1]
        ax.loglog(a["tau_s"], a["adev"], ".-", label=name)
    axes[0].set_ylabel("Allan deviation, m/s²")
    axes[1].set_ylabel("Allan deviation, rad/s")
    for ax in axes:
        ax.set_xlabel("τ, s")
        ax.grid(True, which="both", lw=0.3)
        ax.legend()
    fig.suptitle(f"segment {rep['segment']}, {rep['duration_s']:.0f} s at {rep['rate_hz']:g} Hz")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def summary_markdown(doc: dict[str, Any], allan: dict[str, Any] | None = None) -> str:
    m = doc["metrics"]
    lines = [f"# IMU calibration: {doc['name']}", "",
             f"χ²/dof acc {m['chi2_dof']['acc']:.3f}, gyr {m['chi2_dof']['gyr']:.3f} "
             f"(noise σ acc {m['noise_sigma']['acc']:.3g}, gyr {m['noise_sigma']['gyr']:.3g}, {m['noise_sigma']['source']})", "",
             "| parameter | value | σ | CRLB σ | unit |", "| --- | --- | --- | --- | --- |"]
    for k, p in doc["parameters"].items():
        lines.append(f"| {k} | {p['value']:.6g} | {p['sigma']:.2g} | {p['crb_sigma']:.2g} | {p['unit']} |")
    lines += ["", "| segment | role | kind | calibrated | error |", "| --- | --- | --- | --- | --- |"]
    for s in m["segments"]:
        if s["kind"] == "static":
            lines.append(f"| {s['segment']} | {s['role']} | static | {s['specific_force_mps2']:.4f} m/s² | {s['magnitude_error_mps2']:+.4f} m/s² |")
        else:
            lines.append(f"| {s['segment']} | {s['role']} | {s['kind']} | {s['angle_deg']:.3f}° | {s['angle_error_deg']:+.3f}° |")
    if allan:
        lines += ["", f"Allan deviation of segment {allan['segment']} ({allan['duration_s']:.0f} s):", "",
                  "| output | N | B | K |", "| --- | --- | --- | --- |"]
        for name, a in allan["axes"].items():
            u = allan["units"][name[:3]]
            lines.append(f"| {name} | {term_text(a, 'N', u)} | {term_text(a, 'B', u)} | {term_text(a, 'K', u)} |")
    return "\n".join(lines) + "\n"


def write_report(ds: ImuDataset, res: ImuFit, doc: dict[str, Any], directory: str | Path) -> list[Path]:
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    files = [plot_residuals(res, d / "residuals.png")]
    allan = None
    if np.any(ds.kind == "static"):
        allan = allan_report(ds, p=res.p[:24])
        files.append(plot_allan(allan, d / "allan.png"))
    (d / "summary.md").write_text(summary_markdown(doc, allan), encoding="utf-8")
    return files + [d / "summary.md"]


def write_diagnosis_report(result: dict[str, Any], directory: str | Path) -> Path:
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    c = result["chi2_test"]
    lines = [f"# IMU diagnosis: {result['name']}", "", f"base model χ²/dof {c['chi2_dof']:.3f} (p = {c['p_value']:.2g})", ""]
    for cause in result["causes"]:
        lines.append(f"- **{cause['effect']}**: {cause['evidence']}")
    for r in result["observability"]:
        if r["unobservable"]:
            lines.append(f"- unobservable: {r['effect']} ({r.get('reason') or 'power %.2f' % r['power_max']}); reveal: {r['reveal_hint']}")
        elif r.get("not_applicable"):
            lines.append(f"- not applicable: {r['effect']} ({r['reason']})")
    path = d / "diagnosis.md"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path
