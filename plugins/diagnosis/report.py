"""The diagnosis report: residual vectors before/after, residuals against the named variables
(periodogram, phase plot, time), the candidates' score table, as PNG plus a Markdown summary."""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np


def write_report(d: Any, out: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    res = d.result
    figs = []
    # residual vectors over the image, before and after
    fovs = sorted(np.unique(d.baseline.obs.fov))
    fig, axes = plt.subplots(2, len(fovs), figsize=(4 * len(fovs), 8), squeeze=False)
    for row, (stage, label) in enumerate(((d.baseline, "base model"), (d.extended, "extended model"))):
        uv = stage.obs.uv_px
        r = stage.fit.residuals_px
        scale = 200.0 / max(np.percentile(np.linalg.norm(d.baseline.fit.residuals_px, axis=1), 95), 1e-6)
        for k, f in enumerate(fovs):
            m = stage.obs.fov == f
            ax = axes[row, k]
            ax.quiver(uv[m, 0], uv[m, 1], r[m, 0], r[m, 1], angles="xy", scale_units="xy", scale=1 / scale, width=0.003)
            ax.set_title(f"FOV {f}, {label}: rms {np.sqrt(np.mean(r[m] ** 2)):.4f} px")
            ax.set_xlim(0, stage.model.geometry.image_size_px[0])
            ax.set_ylim(stage.model.geometry.image_size_px[1], 0)
            ax.set_aspect("equal")
    fig.tight_layout()
    figs.append(_save(fig, out / "residual_vectors.png"))
    # periodograms of the residuals against each axis angle
    if d.scans:
        fig, axes = plt.subplots(1, len(d.scans), figsize=(5 * len(d.scans), 3.5), squeeze=False)
        for ax, (axis, scan) in zip(axes[0], d.scans.items()):
            ax.semilogx(scan["periods_deg"], scan["scan"])
            ax.set_xlabel(f"period of the {axis} angle (deg)")
            ax.set_ylabel("Δχ² (2 dof)")
            ax.set_title(f"{axis}: best {scan['period_deg']:.3f}°")
        fig.tight_layout()
        figs.append(_save(fig, out / "periodogram.png"))
    # residual against sub-pixel phase and time (base model)
    st = d.baseline
    r = st.fit.residuals_px
    fig, axes = plt.subplots(1, 3, figsize=(15, 3.5))
    pred = st.obs.uv_px - r
    axes[0].plot(pred[:, 0] % 1.0, r[:, 0], ".", ms=2, label="u")
    axes[0].plot(pred[:, 1] % 1.0, r[:, 1], ".", ms=2, label="v")
    axes[0].set_xlabel("sub-pixel phase")
    axes[0].set_ylabel("residual (px)")
    axes[0].legend()
    axes[1].plot(st.obs.t_s, np.linalg.norm(r, axis=1), ".", ms=2)
    axes[1].set_xlabel("time (s)")
    axes[1].set_ylabel("|residual| (px)")
    centre = np.array([[st.model.fov_values(st.fit.p, f)[k] for k in ("x0", "y0")] for f in st.obs.fov])
    dv = pred - centre
    rad = np.linalg.norm(dv, axis=1)
    axes[2].plot(rad, np.sum(r * dv, 1) / np.maximum(rad, 1e-9), ".", ms=2)
    axes[2].set_xlabel("radius (px)")
    axes[2].set_ylabel("radial residual (px)")
    fig.tight_layout()
    figs.append(_save(fig, out / "residual_vs_variables.png"))
    var = (res.get("unexplained") or {}).get("variable")
    if var:
        figs.append(_remaining(d.extended, var, out / "remaining_residuals.png"))
    from .commands import summary_lines

    first = summary_lines(res)
    lines = [f"# Diagnosis: {res.get('name') or res.get('source', '')}", "", f"**{first[0]}**", "",
             f"χ² test of the base model: χ²/dof = {res['chi2_test']['chi2_dof']:.4f}, p = {res['chi2_test']['p_value']:.3g} "
             f"(σ {res['chi2_test']['sigma_px']} px from {res['chi2_test']['sigma_source']})", "",
             "## Causes", ""]
    for c in res["causes"] or [{"effect": "none", "parameters": {}, "evidence": "the base model explains the data"}]:
        pars = ", ".join(f"{k} = {v['value']:.4g} ± {v['sigma']:.2g}" if v.get("sigma") is not None else f"{k} = {v['value']}"
                         for k, v in c["parameters"].items())
        mark = " *(provisional: does not survive the joint refit)*" if c.get("provisional") else ""
        lines.append(f"- **{c['effect']}**{mark} {pars} — {c['evidence']}")
    u = res.get("unexplained")
    if u:
        lines += ["", "## Unexplained", "",
                  f"The extended model is not consistent with the noise (χ²/dof {u['chi2_dof']:.3f}, "
                  f"{100 * (1 - res['selection']['alpha']):g} % band "
                  f"{u['chi2_dof_band'][0]:.3f}–{u['chi2_dof_band'][1]:.3f})."]
        if u.get("variable"):
            t, hb = u["test"], u.get("hidden_bias", {})
            lines.append(f"Residual structure vs **{u['variable']}**: statistic {t['statistic']:.1f} on {t['dof']} dof, "
                         f"p = {t['p_value']:.2g}, {u['structure_px']:.3g} px RMS; the calibration bias it could hide: "
                         f"intra-FOV {_fmt(hb.get('intra_fov_rad'))} rad, inter-FOV {_fmt(hb.get('inter_fov_rad'))} rad "
                         "(remaining residuals against it: remaining_residuals.png).")
    for a in res.get("aliases", []):
        lines += ["", f"## Period ambiguity ({a['axis']} axis)", "",
                  "| period (deg) | Δχ² of the scan | χ² left |", "|---|---|---|"]
        lines += [f"| {p_:.4g} | {s_:.1f} | {c_:.1f} |" for p_, s_, c_ in zip(a["periods_deg"], a["statistics"], a["chi2_left"])]
        lines.append(f"\nNamed: {a['named_period_deg']:.4g}° (the longest). Separated by: "
                     f"{'; '.join(a['separated_by']) or 'none of the tracks tried'}.")
    lines += ["", "## Before / after", "", "| | residual rms (px) | χ²/dof | intra-FOV (rad) | inter-FOV (rad) |", "|---|---|---|---|---|"]
    for key in ("baseline", "extended"):
        s = res[key]
        lines.append(f"| {key} | {s['residual_rms_px']:.4f} | {s['chi2_dof']:.4f} | {_rms(s['intra_fov_rad']):.3e} | {_rms(s['inter_fov_rad']):.3e} |")
    lines += ["", "## Candidates", "", "| step | effect | settings | dof | Δχ² | p | p adjusted | ΔBIC | test intra | test inter |",
              "|---|---|---|---|---|---|---|---|---|---|"]
    for c in res["candidates"]:
        lines.append(f"| {c['step']} | {c['effect']} | {settings_text(c['effect'], c['settings'])} | {c['dof']} | {c['delta_chi2']:.1f} | {c['p_value']:.2g} | "
                     f"{c['p_adjusted']:.2g} | {c.get('delta_bic', float('nan')):.1f} | {_fmt(c.get('test_intra_fov_rad'))} | {_fmt(c.get('test_inter_fov_rad'))} |")
    lines += ["", "## Not observable on this track", ""]
    for o in res["observability"]:
        if o["unobservable"] or o["partly_unobservable"]:
            kind = "unobservable" if o["unobservable"] else "partly unobservable"
            sett = settings_text(o["effect"], o["settings"])
            lines.append(f"- {o['effect']}{f' ({sett})' if sett else ''}: {kind} (power {o['power_max']:.2f} at "
                         f"{values_text(o['effect'], o['stated'])}); "
                         f"hidden bias intra {_fmt(o['hidden_bias'].get('intra_fov_rad'))}, inter {_fmt(o['hidden_bias'].get('inter_fov_rad'))} rad; "
                         f"revealed by: {', '.join(o.get('revealed_by', [])) or o['reveal_hint']}")
    lines += ["", *[f"![{p.stem}]({p.name})" for p in figs], ""]
    path = out / "diagnosis.md"
    path.write_text("\n".join(lines), encoding="utf-8")
    return path


def _remaining(stage: Any, variable: str, path: Path) -> Path:
    """The extended model's residuals (u, v) against the variable the failing residual test points at."""
    import matplotlib.pyplot as plt

    obs, r = stage.obs, stage.fit.residuals_px
    pred = obs.uv_px - r
    axes_ = ("outer", "middle", "inner")
    if variable.endswith("_angle") and variable[:-6] in axes_:
        x, label = obs.angles_deg[:, axes_.index(variable[:-6])], f"{variable[:-6]} angle (deg)"
    elif variable == "time":
        x, label = obs.t_s, "time (s)"
    elif variable == "subpixel_phase":
        x, label = pred % 1.0, "sub-pixel phase"
    elif variable == "radius":
        x, label = np.linalg.norm(pred - np.asarray(stage.model.geometry.image_size_px) / 2, axis=1), "radius (px)"
    elif variable == "image_position":
        x, label = pred[:, 0], "u (px)"
    else:
        x, label = np.arange(len(obs)), "point"
    fig, ax = plt.subplots(figsize=(8, 3.5))
    ax.plot(x, r[:, 0], ".", ms=2, label="u")
    ax.plot(x, r[:, 1], ".", ms=2, label="v")
    ax.set_xlabel(label)
    ax.set_ylabel("extended-model residual (px)")
    ax.set_title(f"what is left: residuals against {variable}")
    ax.legend()
    fig.tight_layout()
    return _save(fig, path)


def _rms(d: dict) -> float:
    return float(np.sqrt(np.mean(np.square(list(d.values()))))) if d else float("nan")


SETTING_UNITS = {"deg": "°", "px": " px", "s": " s"}  # a setting's unit from its name's suffix (``period_deg``)


def settings_text(eid: str, settings: dict[str, Any]) -> str:
    """An effect's settings by name with their units (``axis outer, period 2°``); for a fit mode (outliers: a robust loss, whose settings only simulate
    the effect) the mode instead."""
    from .diagnose import registry_effects

    mode = getattr(registry_effects().get(eid), "fit_options", {}).get("loss")
    if mode:
        return f"robust fit ({mode} loss)"
    out = []
    for k, v in settings.items():
        name, _, suffix = k.rpartition("_")
        unit = SETTING_UNITS.get(suffix) if name else None
        text = f"{v:.4g}" if isinstance(v, float) else str(v)
        out.append(f"{name} {text}{unit}" if unit else f"{k} {text}")
    return ", ".join(out)


def values_text(eid: str, values: dict[str, float]) -> str:
    """Parameter values of an effect by name with their units (docs/conventions.md §8): ``tau_x = 0.003 rad, …``."""
    from metrostand.output import with_unit

    from .diagnose import registry_effects

    cls = registry_effects().get(eid)
    units = {p.name: p.unit for p in getattr(cls, "global_params", ()) + getattr(cls, "fov_params", ())}
    return ", ".join(with_unit(f"{k} = {v:.3g}", units.get(k)) for k, v in values.items())


def _fmt(x: Any) -> str:
    return "–" if x is None else f"{x:.2e}"


def _save(fig: Any, path: Path) -> Path:
    import matplotlib.pyplot as plt

    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
