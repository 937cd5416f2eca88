"""``report.md`` of a design: σ per quantity against the paper's, lab time against the paper's and the bound,
each effect's detection significance, and the Monte Carlo when run."""
from __future__ import annotations

from typing import Any


def _h(seconds: float) -> str:
    return f"{seconds / 3600:.2f} h ({seconds:.0f} s)"


def describe(c: dict[str, Any], points: int) -> str:
    """One sentence on a designed track (a grid candidate, a rounded allocation or a swept raster)."""
    if c.get("kind") == "sweep":
        return (f"per FOV a raster of {c['lines']} lines swept by the {c['axis']} axis over ±{c['half_width_deg']:g}° (spacing "
                f"{c['spacing_deg']:.4g}°, cut to the image) at {c['inner_stations']} inner-axis station(s), {c['passes']} pass(es) "
                f"(each later one in reverse order), {c['rate_deg_s']:.4g} deg/s; {points} frames in all, each its own point at "
                "its exposure's mid-time angles.")
    if c.get("kind") == "allocated":
        return (f"the information bound's continuous design rounded up: {points} visits of {c['frames']} frames "
                f"(about {c['total_frames']} frames) to the points holding 99 % of its frames, in cycles per FOV and "
                f"inner-axis station (revisits), settle {c['settle_s']:g} s"
                + ("" if not c.get("complement") else f"; then per FOV a {c['complement']['side']} × {c['complement']['side']} "
                   f"grid of ±{c['complement']['half_width_deg']:g}° at {c['complement']['inner_stations']} station(s), one chunk a point")
                + ".")
    return (f"per FOV a grid of {c['side']} × {c['side']} points of ±{c['half_width_deg']:g}° (step {c['step_deg']:.4g}°) at "
            f"{c['inner_stations']} inner-axis station(s), {c['order']} order, {c['frames']} frames per point, settle "
            f"{c['settle_s']:g} s; {points} points in all (those whose star would leave the image are left out).")


def families_line(fam: dict[str, Any]) -> str:
    """Which family won and by how much; for the loser, its frames against the bound's (why it loses or wins)."""
    parts = []
    for key, name in (("stop_and_stare", "stop-and-stare"), ("sweep", "swept")):
        f = fam[key]
        parts.append(f"best {name} track: none feasible" if f is None else
                     f"best {name} track {_h(f['lab_time_s'])} = {f['over_paper']:.3f} of the paper's, {f['frames']} frames "
                     f"({f['frames_over_bound']:.2f} × the bound's), exposures {100 * f['exposure_share']:.0f} % of its time")
    win = fam["winner"].replace("_", "-")
    tail = "" if fam["other_over_winner"] is None else f" by a factor {fam['other_over_winner']:.3f} in lab time"
    return "; ".join(parts) + f". Winner: {win}{tail}."


def margin_line(m: dict[str, Any]) -> str:
    """The a-priori edge margin of the design's points, per FOV."""
    a = m["a_priori"]
    per = "; ".join(f"FOV {f}: u {v['u_px'][0]:.0f}–{v['u_px'][1]:.0f} px, v {v['v_px'][0]:.0f}–{v['v_px'][1]:.0f} px"
                    for f, v in m["fovs"].items())
    return (f"**Edge margin**: a point is kept only if its star's nominal spot lies {a['k']:g} a-priori σ inside the image "
            f"(star ±{a['star_deg']:g}°, install ±{a['install_deg']:g}°, mounting ±{a['mount_deg']:g}°, principal point "
            f"±{a['principal_point_px']:g} px, focal length ±{a['focal_mm']:g} mm, rectangular; at least {m['floor_px']:g} px): {per}.")


def report_markdown(doc: dict[str, Any]) -> str:
    d, p, b, sb = doc["design"], doc["paper"], doc["bound"], doc["sweep_bound"]
    lines = ["# Designed calibration track", "",
             f"Stand `{doc['stand']}`, centroid σ {doc['sigma_px']:g} px per frame, frame period {doc['frame_period_s']:g} s.", "",
             f"**Track** ({d['family'].replace('_', '-')}): {describe(d['candidate'], d['points'])}", "",
             f"**Stop and stare against sweeps**: {families_line(doc['families'])} A swept line spends its frames evenly "
             "along it; the bound's design puts them on few points (image corners, edges, centre), so the frames a "
             f"family needs over the bound's measure how well it can follow the information. Whatever their rates, passes "
             f"and order, tracks swept along whole lines of the pool need at least {sb['frames_lower']:.0f} frames "
             f"({_h(sb['seconds_lower'])} of exposures"
             + ("" if sb["over_stop_and_stare"] is None else f", {sb['over_stop_and_stare']:.3f} of the best stop-and-stare "
                                                               "track's lab time")
             + ").", "",
             "| | lab time | of the paper's |", "| --- | --- | --- |",
             f"| paper's protocol (33 × 33 × 30 frames) | {_h(p['lab_time_s'])} | 1 |",
             f"| designed track | {_h(d['lab_time_s'])} | {d['lab_time_over_paper']:.3f} |",
             f"| information bound (continuous relaxation, exposures only) | {_h(b['seconds_lower'])} | {b['over_paper']:.3f} |",
             f"| swept tracks' bound (the relaxation over {sb['lines']} whole lines, exposures only) | {_h(sb['seconds_lower'])} | "
             f"{sb['over_paper']:.3f} |", "",
             "Lab time: the dry run's model (trapezoidal moves at the stand's rate and acceleration limits, the axes' "
             "settle, the procedure's settle, frames × frame period). The bound is the certified least number of frames "
             f"({b['frames_lower']:.0f}; the best continuous design found needs {b['frames_design']:.0f}, on {b['support']} of "
             f"{b['points']} candidate points) times the frame period: no track on this stand meets the targets in less time.", "",
             margin_line(doc["edge_margin"]), "",
             "## Predicted σ (Fisher information at the nominal values)", "",
             "| quantity | paper's σ | target | design σ | design / paper |", "| --- | --- | --- | --- | --- |"]
    for q, t in doc["targets"].items():
        lines.append(f"| {q} | {p['sigma'][q]:.3e} | {t:.3e} | {d['sigma'][q]:.3e} | {d['sigma_over_paper'][q]:.3f} |")
    lines += ["", "## Effects: detection significance (size / σ, smallest over the effect's parameters)", "",
              "| effect | size (× stated) | paper's protocol | designed track |", "| --- | --- | --- | --- |"]
    for e, z in d["significance"].items():
        lines.append(f"| {e} | {doc['effect_scale'].get(e, 1.0):g} | {p['significance'].get(e, float('nan')):.1f} | {z:.1f} |")
    for e, v in doc.get("not_revealable", {}).items():
        lines.append(f"| {e} | {doc['effect_scale'].get(e, 1.0):g} | not revealable by any candidate track ({v['significance_on_pool']:.2g}σ "
                     "on every point of the bound's pool) | — |")
    mc = doc.get("monte_carlo")
    if mc:
        lines += ["", f"## Monte Carlo ({mc['trials']} trials each, seed {mc['seed']})", "",
                  "| quantity | paper RMSE | design RMSE | design / paper |", "| --- | --- | --- | --- |"]
        for q in doc["targets"]:
            a, bb = mc["paper"][q]["rmse"], mc["design"][q]["rmse"]
            lines.append(f"| {q} | {a:.3e} | {bb:.3e} | {bb / a:.3f} |")
    s = doc["search"]
    lines += ["", f"Search: {s['candidates'] - s['sweep_candidates']} grid candidates, {s['sweep_candidates']} swept rasters "
              f"({s['feasible']} feasible in all) and the rounded allocation, in {s['seconds']:.0f} s."]
    for name, e in (("best grid candidate", s["best_grid"]), ("rounded allocation", s["allocated"]),
                    ("best swept raster", s.get("best_sweep"))):
        if e is not None:
            lines.append(f"- {name}: {describe(e['candidate'], e['points'])} Lab time {_h(e['lab_time_s'])}.")
    return "\n".join(lines) + "\n"
