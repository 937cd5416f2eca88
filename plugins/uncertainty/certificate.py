"""Calibration certificates from a budget document (ISO/IEC 17025 §7.8; docs/uncertainty.md): PDF and HTML.

One content model (:func:`content`: sections of paragraphs, tables and figures) is written twice: the PDF
through matplotlib's PDF backend (A4 pages of text, tables and the plots; TrueType fonts, so the text
stays extractable), the HTML through a Jinja2 template (the plots embedded as PNG). Library choice:
matplotlib is already a dependency and draws the plots; Jinja2 escapes every value it inserts.

A certificate of a run log names the log's SHA-256 where a program reads it without extracting text
(:data:`RUN_HASH_MARK` + the hex digest): in the PDF's document information (``Keywords``, an uncompressed
ASCII string) and in the HTML's ``<meta name="keywords">``; the archive files it under that run (docs/archive.md).
"""
from __future__ import annotations

import base64
import datetime as dt
import io
import math
import textwrap
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from metrostand.errors import UserError
from metrostand.limits import RULES, Limit
from metrostand.validation import Issue, Marks, ValidationFailed, best_schema_error, load_schema, load_validated

from .inputs import SI_UNIT, UNITS
from .names import ACCEPT_SUSPECT, ACCEPT_UNTRACEABLE, FORMAT

RUN_HASH_MARK = "metrostand-run-sha256:"  # + 64 hex digits: the run log a certificate certifies
RULE_TEXT = {  # the rules of metrostand.limits, as the certificate states them; the guard band is the result's U
    "simple_acceptance": "simple acceptance (ILAC-G8:09/2019 §4.2.1, guard band w = 0): pass if the measured value is within "
                         "the tolerance limits; the risk of a false accept can reach 50 % near a limit",
    "guarded_acceptance": "guarded acceptance (ILAC-G8:09/2019 §4.2.2, guard band w = U): pass if the measured value is within "
                          "the tolerance limits narrowed by its expanded uncertainty; risk of a false accept below 2.5 %",
}
SECTIONS = ("Calibration laboratory", "Customer", "Item calibrated", "Procedure and software", "Conditions",
            "Results", "Measurement uncertainty", "Traceability of the Type B inputs", "Raw data",
            "Statement of conformity", "Plots", "Authorisation")
LAB_SCHEMA = {
    "type": "object", "required": ["lab"], "additionalProperties": False,
    "properties": {
        "lab": {"type": "object", "required": ["name", "address"], "additionalProperties": False,
                "properties": {k: {"type": "string"} for k in ("name", "address", "accreditation", "contact", "certificate_prefix")}},
        "signatory": {"type": "object", "additionalProperties": False,
                      "properties": {"name": {"type": "string"}, "function": {"type": "string"}}},
        "procedure": {"type": "object", "additionalProperties": False,
                      "properties": {k: {"type": "string"} for k in ("id", "title", "version")}},
        "item_device": {"type": "string", "description": "the run log's device that is the item (default: the one named sensor)"},
    },
}
TOLERANCE = {"type": "object", "additionalProperties": False, "minProperties": 1,
             "properties": {"lower": {"type": "number"}, "upper": {"type": "number"},
                            "unit": {"type": "string", "description": "the limits' unit (default: deg for an angle, "
                                                                      "else the measurand's unit)"}}}
ANGLE_SHOWN = "deg"  # angles in files and on the certificate are degrees (docs/conventions.md); the budget keeps rad
CUSTOMER_SCHEMA = {
    "type": "object", "required": ["customer"], "additionalProperties": False,
    "properties": {
        "customer": {"type": "object", "required": ["name"], "additionalProperties": False,
                     "properties": {k: {"type": "string"} for k in ("name", "address", "order", "contact")}},
        "decision_rule": {"enum": list(RULES)},  # metrostand.limits' rules; the guard band is each result's U
        "tolerances": {"type": "object", "additionalProperties": TOLERANCE,
                       "description": "per measurand key (f[1], 2->1.yaw, acc.s_x ...): limits in deg for an angle, "
                                      "else in the measurand's unit, or in the tolerance's own unit"},
    },
}


def read_profile(path: str | Path, schema: dict[str, Any]) -> tuple[dict[str, Any], Marks]:
    """A lab profile or customer file, validated as a stand file is (errors name file, line and column; no .nan or
    .inf; a tolerance whose lower limit is above its upper one), and the marks of its keys."""
    data, marks = load_validated(path, schema)[:2]
    issues = []
    for key, lim in (data.get("tolerances") or {}).items():
        if lim.get("lower") is not None and lim.get("upper") is not None and lim["lower"] > lim["upper"]:
            line, col = marks.key.get(("tolerances", key, "lower"), (0, 0))
            issues.append(Issue(str(path), line, col, f"tolerances.{key}", f"lower {lim['lower']:g} is above upper "
                                f"{lim['upper']:g} — give the lower limit first (lower ≤ upper)"))
    if issues:
        raise ValidationFailed(issues)
    return data, marks


def _fmt(x: float | None, digits: int = 2) -> str:
    """x with ``digits`` significant digits of its own (uncertainties: JCGM 100 §7.2.6), '∞' for None."""
    if x is None:
        return "∞"
    if x == 0 or not math.isfinite(x):
        return f"{x:g}"
    return f"{x:.{digits}g}"


def value_and_U(x: float, U: float) -> tuple[str, str]:
    """A result as printed (JCGM 100 §7.2.6): its expanded uncertainty U to two significant digits (trailing zeros
    kept: 4.0e-4 is '0.00040'), the value rounded to the same decimal place; the one formatting of the results and
    the conformity tables; below 1e-3 (value and U) both in exponent notation, the value's mantissa to U's decimal
    place (-1.320e-05 with 4.1e-07). U of 0 or not finite: the value to 10 significant digits and U as it is."""
    if not (U > 0 and math.isfinite(U)):
        return f"{x:.10g}", f"{U:g}"
    dec = 1 - math.floor(math.log10(U))
    if round(U, dec) >= 10.0 ** (2 - dec):  # 0.0996 rounds to 0.10: two digits one place up
        dec -= 1
    if dec > 15 or max(abs(x), U) < 1e-3:  # small numbers: -1.320e-05 with 4.1e-07, not 0.00001320
        e = math.floor(math.log10(max(abs(round(x, dec)), round(U, dec))))  # the value's exponent (U's if larger)
        return f"{round(x, dec) / 10.0 ** e:.{max(0, dec + e)}f}e{e:+03d}", f"{round(U, dec):.1e}"
    if dec >= 0:
        return f"{x:.{dec}f}", f"{U:.{dec}f}"
    return f"{round(x, dec):.0f}", f"{round(U, dec):.0f}"


@dataclass(frozen=True)
class CheckedBudget:
    """A ``metrostand-budget/1`` document that passed :func:`check_budget` (which makes it)."""

    doc: dict[str, Any]

    def for_customer(self, customer: dict[str, Any] | None, marks: Marks | None = None) -> Certifiable:
        """With its :func:`conformity` to the ``customer``'s tolerances (a UserError when they name other measurands;
        ``marks``: the customer file's, :func:`read_profile`)."""
        return Certifiable(self.doc, customer, conformity(self.doc, customer, marks))


@dataclass(frozen=True)
class Certifiable:
    """What :func:`write_certificate` writes, checked once: a checked budget, the customer (None: none given) and
    the budget's conformity to its tolerances (None: none given); made by :meth:`CheckedBudget.for_customer`."""

    budget: dict[str, Any]
    customer: dict[str, Any] | None
    conformity: dict[str, Any] | None


def check_budget(budget: Any) -> CheckedBudget:
    """``budget`` as a :class:`CheckedBudget`; a UserError (naming the first wrong field) unless it is a
    ``metrostand-budget/1`` document (schemas/metrostand-budget-1.schema.json)."""
    fmt = budget.get("format") if isinstance(budget, dict) else None
    if fmt != FORMAT:
        raise UserError(f"not a budget document (format {fmt!r}, expected {FORMAT})",
                        hint="give the JSON that metrostand budget wrote")
    found = best_schema_error(budget, load_schema("metrostand-budget-1.schema.json"))
    if found is not None:
        where, err = found
        raise UserError(f"{where}: {err.message}", hint="give the JSON that metrostand budget wrote")
    return CheckedBudget(budget)


def conformity(budget: dict[str, Any], customer: dict[str, Any] | None, marks: Marks | None = None) -> dict[str, Any] | None:
    """Per toleranced measurand: limits, the verdict of the customer's decision rule and its acceptance limits, value, U
    and limits in the tolerance's unit (:func:`tolerance_unit`). A tolerance of a measurand the budget has not is a
    UserError, at its key in the customer file when ``marks``."""
    tol = (customer or {}).get("tolerances") or {}
    if not tol:
        return None
    rule = customer.get("decision_rule", "simple_acceptance")  # type: ignore[union-attr]
    by_key = {m["key"]: m for m in budget["measurands"]}
    unknown = [k for k in tol if k not in by_key]
    if unknown:
        line, col = marks.at(("tolerances", unknown[0]), key=True) if marks else (None, None)
        raise UserError(f"tolerances for {', '.join(unknown)}: not among the budget's measurands "
                        f"({', '.join(by_key)})", file=marks.file if marks else None, line=line, col=col,
                        hint="name measurands of the budget")
    rows = []
    for key, lim in tol.items():
        m = by_key[key]
        unit, factor = tolerance_unit(key, m["unit"], lim.get("unit"), marks)
        value, U = m["value"] * factor, m["expanded_uncertainty"] * factor  # in the limits' unit
        limit = Limit(key, unit, lim.get("lower"), lim.get("upper"), rule, by_u=rule == "guarded_acceptance")
        lo, hi = limit.acceptance(U)
        rows.append({"key": key, "unit": unit, "value": value, "U": U, "lower": limit.low, "upper": limit.high,
                     "verdict": "pass" if limit.accepts(value, U) else "fail",
                     "acceptance": [None if math.isinf(lo) else lo, None if math.isinf(hi) else hi]})
    return {"rule": rule, "rule_text": RULE_TEXT[rule], "items": rows, "all_pass": all(r["verdict"] == "pass" for r in rows)}


def tolerance_unit(key: str, unit: str, given: str | None, marks: Marks | None = None) -> tuple[str, float]:
    """The unit of a tolerance on a measurand in ``unit`` and the factor from ``unit`` to it: the tolerance's own
    ``given`` unit, else deg for an angle (angles in files are degrees, docs/conventions.md), else ``unit``. A
    ``given`` unit of another quantity is a UserError, at its ``unit:`` in the customer file when ``marks``."""
    if given is None:
        given = ANGLE_SHOWN if SI_UNIT.get(unit) == "rad" else unit
    if given == unit:
        return given, 1.0
    if given in UNITS and unit in UNITS and SI_UNIT[given] == SI_UNIT[unit]:
        return given, UNITS[unit] / UNITS[given]
    line, col = marks.at(("tolerances", key, "unit")) if marks else (None, None)
    same = sorted(u for u in UNITS if SI_UNIT[u] == SI_UNIT.get(unit)) or [unit]
    raise UserError(f"tolerances.{key}.unit: {given!r} is not a unit of {key} (in {unit})", file=marks.file if marks else None,
                    line=line, col=col, hint=f"give the limits in {' or '.join(same)}")


def shown(value: float, unit: str) -> tuple[float, str]:
    """A quantity as the certificate shows it: angles (a budget keeps rad) in deg, the rest as they are; ``value``
    may be an uncertainty (the factor is the same)."""
    return (value * UNITS[unit] / UNITS[ANGLE_SHOWN], ANGLE_SHOWN) if SI_UNIT.get(unit) == "rad" else (value, unit)


def untraceable(budget: dict[str, Any]) -> list[str]:
    """Why the budget's results are not a measurement of a physical unit traceable to the SI, empty when nothing says
    so: a stand of simulated devices (``stand.simulated``) or simulated data (``data.simulated``), Type B inputs that
    name no certificate (assumed values)."""
    found = []
    sim = budget["stand"].get("simulated") or []
    if sim or budget["data"].get("simulated"):
        found.append("simulated stand: not a measurement of a physical unit ("
                     + (f"simulated devices: {', '.join(sim)}" if sim else "the data set holds a simulator's truth") + ")")
    assumed = [x["id"] for x in budget["inputs"] if not x.get("certificate")]
    if assumed:
        found.append("traceability not established: inputs assumed ("
                     + (f"none of the {len(assumed)} Type B inputs names a certificate" if len(assumed) == len(budget["inputs"])
                        else f"{len(assumed)} of {len(budget['inputs'])} Type B inputs name no certificate: {', '.join(assumed)}")
                     + ")")
    return found


def _identity(budget: dict[str, Any], lab: dict[str, Any]) -> list[list[str]]:
    devices = budget["data"].get("devices") or {}
    name = lab.get("item_device") or ("sensor" if "sensor" in devices else None)
    if name and name in devices:
        ident = devices[name]
        return [["device (as it reported itself)", name]] + [[k, str(v)] for k, v in ident.items()]
    ds = (budget.get("analysis") or {}).get("dataset") or {}
    return [["data set", str(ds.get("name", budget["data"]["path"]))],
            ["identity", "not reported by the device (data set input: the identity is the data set's)"]]


def notice(budget: dict[str, Any]) -> str | None:
    """The certificate's statement of what the data's own checks reject (``budget["suspect"]``), None when nothing."""
    s = budget.get("suspect")
    if s is None:
        return None
    return (f"SUSPECT RESULT: {s['statement']}. The results below are not supported by the data's own checks; "
            f"this certificate was issued on request ({ACCEPT_SUSPECT}).")


def untraceable_notice(budget: dict[str, Any]) -> str | None:
    """The certificate's statement of :func:`untraceable`, None when nothing."""
    found = untraceable(budget)
    if not found:
        return None
    return (f"NOT TRACEABLE: {'; '.join(found)}. The results below are not a calibration traceable to the SI and the "
            f"laboratory's accreditation does not cover them; this certificate was issued on request ({ACCEPT_UNTRACEABLE}).")


def notices(budget: dict[str, Any]) -> list[str]:
    """What the certificate states in bold under its title and first in its results: :func:`notice`,
    :func:`untraceable_notice`."""
    return [n for n in (notice(budget), untraceable_notice(budget)) if n]


def stand_version(recorded: dict[str, Any] | None) -> list[str]:
    """What the certificate says of a stand file other than the one the run log recorded (``stand.recorded``)."""
    if recorded is None or recorded["identical"]:
        return []
    parts = [f"{what}: {', '.join(recorded[k])}" for k, what in (("changed", "changed"), ("added", "added"),
                                                                  ("removed", "removed")) if recorded[k]]
    return [f"The stand file is not the one the run log recorded (SHA-256 {recorded['sha256']}): "
            + (f"Type B inputs {'; '.join(parts)}." if parts else "its Type B inputs are the same, other content differs.")]


def content(cert: Certifiable, lab: dict[str, Any], number: str, issued: dt.date) -> list[dict[str, Any]]:
    """The certificate's sections: ``{"title", "paragraphs": [...], "tables": [{"header", "rows", "caption"?}], "figures": [...]}``."""
    budget, customer = cert.budget, cert.customer
    data, run = budget["data"], budget["data"].get("run") or {}
    L = lab["lab"]
    proc = lab.get("procedure") or {}
    sw = budget.get("software") or {}
    secs: list[dict[str, Any]] = []

    def sec(title: str, paragraphs: list[str] = (), tables: list[dict[str, Any]] = (), figures: list[str] = ()) -> None:  # type: ignore[assignment]
        secs.append({"title": title, "paragraphs": list(paragraphs), "tables": list(tables), "figures": list(figures)})

    warnings = notices(budget)
    accreditation = L.get("accreditation") and (L["accreditation"] + (" (does not cover this certificate's results: they are "
                                                                       "not traceable, see the statement under the title)"
                                                                       if untraceable(budget) else ""))
    sec("Calibration laboratory", [L["name"], L["address"]] + [x for x in (accreditation, L.get("contact")) if x]
        + [f"Certificate number {number}, issued {issued.isoformat()}"])
    c = (customer or {}).get("customer")
    sec("Customer", [c["name"]] + [x for x in (c.get("address"), c.get("order") and f"order {c['order']}") if x]
        if c else ["No customer file was given."])
    sec("Item calibrated", tables=[{"header": ["field", "value"], "rows": _identity(budget, lab)}])
    analysis = budget.get("analysis") or {}
    rows = [["procedure", proc.get("title") or run.get("procedure_name") or analysis.get("analysis", "")],
            ["procedure id / version", f"{proc.get('id', '-')} / {proc.get('version', '-')}"],
            ["analysis", str(analysis.get("analysis", ""))], ["software", f"metrostand {sw.get('metrostand', '?')}"]]
    rows += [[k, v] for k, v in sorted(sw.items()) if k.startswith("plugin:")][:12]
    sec("Procedure and software", tables=[{"header": ["", ""], "rows": rows}])
    when = (dt.datetime.fromtimestamp(int(run["epoch_ns"]) / 1e9, dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
            if run.get("epoch_ns") else "not recorded (data set input)")
    sec("Conditions", [f"Stand {budget['stand']['name']} (stand file SHA-256 {budget['stand']['sha256']}).",
                       *stand_version(budget["stand"].get("recorded")),
                       f"Date of the measurement: {when}.",
                       "Fit: " + (f"{analysis['points']} points, " if analysis.get("points") is not None else "")
                       + f"χ²/dof {_fmt(analysis.get('chi2_dof'), 4)}, {_fmt(analysis.get('dof'), 6)} degrees of freedom.",
                       "Ambient temperature: not logged by this stand."])
    res_rows = [[m["key"], *value_and_U(shown(m["value"], m["unit"])[0], shown(m["expanded_uncertainty"], m["unit"])[0]),
                 shown(1.0, m["unit"])[1], f"{m['coverage_factor']:.2f}", _fmt(m["effective_dof"], 3)] for m in budget["measurands"]]
    more = calibration_tables(budget)
    sec("Results", warnings + ["Each result is followed by its expanded uncertainty U = k·u_c at a coverage probability "
                               f"of about 95 %; angles in {ANGLE_SHOWN}."],
        [{"header": ["quantity", "value", "U", "unit", "k", "ν_eff"], "rows": res_rows}] + more)
    mc = budget.get("monte_carlo")
    para = ["The expanded uncertainties combine the fit's Type A uncertainty with every Type B input below "
            "by linear propagation (JCGM 100); k is Student's t at 95 % for the Welch–Satterthwaite effective "
            "degrees of freedom."]
    if mc:
        bad = [r["key"] for r in budget["comparison"] if not r["agree"]]
        para.append(f"Validated by adaptive Monte Carlo (JCGM 101 §7.9, {mc['trials']} trials, {mc['n_dig']} significant "
                    f"digits): linear and Monte Carlo results agree within JCGM 101 §8's numerical tolerance"
                    + (f" except for {', '.join(bad)}." if bad else " for every quantity."))
    sec("Measurement uncertainty", para)
    sec("Traceability of the Type B inputs", [f"{x[0].upper()}{x[1:]}." for x in untraceable(budget)],
        [{"header": ["input", "value", "u (SI)", "source", "certificate"],
                                                       "rows": [[x["id"], x["declared"], f"{_fmt(x['standard_uncertainty'])} {x['unit']}",
                                                                 x["source"], x["certificate"] or "-"] for x in budget["inputs"]]}])
    sec("Raw data", [f"The results were computed from the run log {Path(data['path']).name}, SHA-256 {data['sha256']}."]
        if data["kind"] == "run_log" else
        [f"The results were computed from the data set {Path(data['path']).name}, SHA-256 {data['sha256']} "
         "of its manifest (the SHA-256 of the lines '<SHA-256>  <name>' of its descriptor and every file it references, "
         "sorted by name):"], [{"header": ["file", "SHA-256"], "rows": [[e["name"], e["sha256"]] for e in data.get("manifest", [])]}]
        if data["kind"] == "dataset" else [])
    conf = cert.conformity
    if conf is None:
        sec("Statement of conformity", ["No tolerances were given: no statement of conformity is made."])
    else:
        sec("Statement of conformity", [f"Decision rule: {conf['rule_text']}.",
                                        "All toleranced quantities conform." if conf["all_pass"] else "Not every toleranced quantity conforms."],
            [{"header": ["quantity", "value", "U", "unit", "lower", "upper", "verdict"],
              "rows": [[r["key"], *value_and_U(r["value"], r["U"]), r["unit"], "-" if r["lower"] is None else f"{r['lower']:g}",
                        "-" if r["upper"] is None else f"{r['upper']:g}", r["verdict"]] for r in conf["items"]]}])
    rmap = analysis.get("residual_map")
    sec("Plots", ["Figure 1: share of each input in the combined variance u_c² of every result."
                  + (f" Figure 2: {rmap.get('caption') or 'the calibration residuals'}." if rmap else "")],
        figures=["budget", "residuals"])
    sig = lab.get("signatory") or {}
    sec("Authorisation", [f"{sig.get('name', '')} {('— ' + sig['function']) if sig.get('function') else ''}".strip() or "signatory: -",
                          "This certificate shall not be reproduced except in full without the laboratory's approval."])
    return secs


def calibration_tables(budget: dict[str, Any]) -> list[dict[str, Any]]:
    """What the calibration document (``analysis.result``) has beside the measurands, where it has it, as tables
    (``caption``, ``header``, ``rows``): each structure matrix M_{S_k}^{S_1} (docs/conventions.md §4: what the user takes
    away) to the decimal place of its z-x-z angles' largest U (rad), the star direction α, β with the fit's σ and the
    section-6 angular-distance errors on the test points (§6); angles in deg."""
    result = (budget.get("analysis") or {}).get("result") or {}
    U = {m["key"]: m["expanded_uncertainty"] for m in budget["measurands"]}
    out = []
    rows = []
    for pair, block in (result.get("structure") or {}).items():
        us = [U[f"{pair}.{a}"] for a in ("yaw", "pitch", "roll") if f"{pair}.{a}" in U]
        if "matrix" in block and us:
            rows += [[pair if i == 0 else "", *(value_and_U(x, max(us))[0] for x in row)] for i, row in enumerate(block["matrix"])]
    if rows:
        out.append({"caption": "Structure matrices M_{S_k}^{S_1} (maps S_k coordinates to S_1, docs/conventions.md §4), each "
                               "element to the decimal place of its z-x-z angles' U: their uncertainty is that of the angles.",
                    "header": ["structure", "column 1", "column 2", "column 3"], "rows": rows})
    params = result.get("parameters") or {}
    star = [[k, *value_and_U(shown(params[k]["value"], params[k]["unit"])[0], shown(params[k]["sigma"], params[k]["unit"])[0]),
             shown(1.0, params[k]["unit"])[1]] for k in ("alpha", "beta")
            if isinstance(params.get(k), dict) and params[k].get("sigma") is not None]
    if star:
        out.append({"caption": "Star direction α, β (docs/conventions.md §3; fitted with the sensor, not budgeted: σ is the "
                               "fit's standard uncertainty).", "header": ["quantity", "value", "σ", "unit"], "rows": star})
    metrics = result.get("metrics") or {}
    dist = [[f"{kind} FOV {k}", f"{shown(v, 'rad')[0]:.3e}", ANGLE_SHOWN]
            for kind, block in (("intra", metrics.get("intra_fov_rad")), ("inter", metrics.get("inter_fov_rad")))
            for k, v in (block or {}).items()]
    if dist:
        out.append({"caption": f"Angular-distance errors (RMS) on the {metrics.get('test_points', '')} test points left out of "
                               "the fit (docs/conventions.md §6).", "header": ["metric", "value", "unit"], "rows": dist})
    return out


# -- plots ------------------------------------------------------------------------------------------
def variance_shares(budget: dict[str, Any]) -> np.ndarray:
    """Per measurand (rows): the share of u_c² of Type A, then of each input in ``budget["inputs"]`` order, (c·u)²/u_c².
    An input whose contribution is already part of Type A (``in_type_a``) has no share of its own."""
    return np.array([[m["type_a"]["standard_uncertainty"] ** 2]
                     + [0.0 if c["in_type_a"] else c["contribution"] ** 2 for c in m["type_b"]]
                     for m in budget["measurands"]]) / np.array([[m["combined_standard_uncertainty"] ** 2]
                                                                  for m in budget["measurands"]])


def budget_figure(budget: dict[str, Any]) -> Any:
    """Stacked horizontal bars: each input's share (c·u)²/u_c² of every measurand's combined variance."""
    import matplotlib.pyplot as plt

    ms = budget["measurands"]
    names = ["Type A"] + [x["id"] for x in budget["inputs"]]
    shares = variance_shares(budget)
    fig, ax = plt.subplots(figsize=(7.5, max(3.0, 0.22 * len(ms) + 1.6)))
    left = np.zeros(len(ms))
    cmap = plt.get_cmap("tab20")
    for j, name in enumerate(names):
        ax.barh(range(len(ms)), shares[:, j], left=left, color=cmap(j % 20), label=name)
        left += shares[:, j]
    ax.set_yticks(range(len(ms)), [m["key"] for m in ms], fontsize=6)
    ax.invert_yaxis()
    ax.set_xlabel("share of u_c²")
    ax.set_xlim(0, 1)
    ax.legend(fontsize=5, loc="lower center", bbox_to_anchor=(0.5, 1.0), ncol=3)
    fig.tight_layout()
    return fig


def residual_figure(budget: dict[str, Any]) -> Any | None:
    """Residual arrows per group (``analysis.residual_map``), or None when the analysis has none."""
    import matplotlib.pyplot as plt

    rmap = (budget.get("analysis") or {}).get("residual_map")
    if not rmap:
        return None
    groups = rmap["groups"]
    fig, axes = plt.subplots(1, len(groups), figsize=(7.5, 7.5 / len(groups) + 0.8), squeeze=False)
    for ax, (label, g) in zip(axes[0], groups.items()):
        dx, dy = np.asarray(g["dx"]), np.asarray(g["dy"])
        scale = max(float(np.sqrt(np.mean(dx ** 2 + dy ** 2))), 1e-12)
        ax.quiver(g["x"], g["y"], dx, dy, angles="xy", scale_units="xy", scale=scale / 60.0, width=0.004)
        ax.set_title(f"{label}: rms {scale:.3g} {rmap['unit']}", fontsize=7)
        ax.set_aspect("equal")
        ax.invert_yaxis()
        ax.tick_params(labelsize=5)
    fig.suptitle("residuals: arrows drawn 60 px long per rms residual", fontsize=8)
    fig.tight_layout()
    return fig


def _png(fig: Any) -> str:
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return base64.b64encode(buf.getvalue()).decode("ascii")


# -- writers ----------------------------------------------------------------------------------------
A4 = (8.27, 11.69)
LINE = 0.0135  # line height as a fraction of the page


class _Pages:
    """A4 pages of flowing text on matplotlib figures (axes-free), saved into a PdfPages."""

    def __init__(self, pdf: Any, footer: str):
        self.pdf, self.footer, self.fig, self.y, self.n = pdf, footer, None, 0.0, 0

    def _new(self) -> None:
        import matplotlib.pyplot as plt

        self.close()
        self.fig = plt.figure(figsize=A4)
        self.n += 1
        self.fig.text(0.08, 0.03, f"{self.footer} — page {self.n}", fontsize=7, color="0.3")
        self.y = 0.95

    def need(self, h: float) -> None:
        if self.fig is None or self.y - h < 0.06:
            self._new()

    def text(self, s: str, size: float = 9, bold: bool = False, family: str = "DejaVu Sans", width: int = 100) -> None:
        for line in textwrap.wrap(s, width) or [""]:
            self.need(LINE * size / 9)
            self.fig.text(0.08, self.y, line, fontsize=size, weight="bold" if bold else "normal", family=family, va="top")
            self.y -= LINE * size / 9 * 1.15

    def table(self, header: list[str], rows: list[list[str]]) -> None:
        cols = [header] + rows
        widths = [min(48, max(len(str(r[i])) for r in cols)) for i in range(len(header))]
        fmt = lambda r: "  ".join(str(c)[:w].ljust(w) for c, w in zip(r, widths))  # noqa: E731
        if any(header):
            self.text(fmt(header), 7, True, "DejaVu Sans Mono", 200)
        for r in rows:
            self.text(fmt(r), 7, False, "DejaVu Sans Mono", 200)

    def figure(self, png: bytes) -> None:
        import matplotlib.image as mpimg

        img = mpimg.imread(io.BytesIO(png), format="png")
        h = 0.84 * A4[0] / A4[1] * img.shape[0] / img.shape[1]
        self.need(h + 0.01)
        ax = self.fig.add_axes((0.08, self.y - h, 0.84, h))
        ax.imshow(img)
        ax.axis("off")
        self.y -= h + 0.01

    def close(self) -> None:
        import matplotlib.pyplot as plt

        if self.fig is not None:
            self.pdf.savefig(self.fig)
            plt.close(self.fig)
            self.fig = None


def write_pdf(path: Path, secs: list[dict[str, Any]], figures: dict[str, str], title: str, keywords: str = "",
              warnings: list[str] = ()) -> None:  # type: ignore[assignment]
    """The certificate PDF; ``keywords`` (ASCII) go into its document information dictionary; ``warnings``
    (:func:`notices`) are printed in bold under the title."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.backends.backend_pdf import PdfPages

    metadata = {"Title": title, "Creator": "metrostand"} | ({"Keywords": keywords} if keywords else {})
    with matplotlib.rc_context({"pdf.fonttype": 42}), PdfPages(path, metadata=metadata) as pdf:
        pages = _Pages(pdf, title)
        pages.text(title, 15, True)
        for warning in warnings:
            pages.text(warning, 10, True)
        for i, s in enumerate(secs, 1):
            pages.need(4 * LINE)
            pages.y -= LINE * 0.6
            pages.text(f"{i}. {s['title']}", 11, True)
            for p in s["paragraphs"]:
                pages.text(p)
            for t in s["tables"]:
                if t.get("caption"):
                    pages.text(t["caption"])
                pages.table(t["header"], t["rows"])
            for f in s["figures"]:
                if figures.get(f):
                    pages.figure(base64.b64decode(figures[f]))
        pages.close()


HTML = """<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<title>{{ title }}</title>
{% if keywords %}<meta name="keywords" content="{{ keywords }}">
{% endif %}<style>
body { font-family: sans-serif; max-width: 60em; margin: 2em auto; }
table { border-collapse: collapse; font-size: 0.85em; }
td, th { border: 1px solid #999; padding: 0.15em 0.5em; text-align: left; }
img { max-width: 100%; }
.notice { border: 3px solid #b00; padding: 0.5em; color: #b00; }
</style>
</head>
<body>
<h1>{{ title }}</h1>
{% for warning in warnings %}<p class="notice"><strong>{{ warning }}</strong></p>
{% endfor %}{% for s in sections %}
<section id="s{{ loop.index }}">
<h2>{{ loop.index }}. {{ s.title }}</h2>
{% for p in s.paragraphs %}<p>{{ p }}</p>
{% endfor %}{% for t in s.tables %}{% if t.caption %}<p>{{ t.caption }}</p>
{% endif %}<table>
{% if t.header|select|list %}<thead><tr>{% for h in t.header %}<th>{{ h }}</th>{% endfor %}</tr></thead>
{% endif %}<tbody>
{% for r in t.rows %}<tr>{% for c in r %}<td>{{ c }}</td>{% endfor %}</tr>
{% endfor %}</tbody>
</table>
{% endfor %}{% for f in s.figures %}{% if figures[f] %}<figure><img alt="{{ f }} plot" src="data:image/png;base64,{{ figures[f] }}"></figure>
{% endif %}{% endfor %}</section>
{% endfor %}
</body>
</html>
"""


def write_html(path: Path, secs: list[dict[str, Any]], figures: dict[str, str], title: str, keywords: str = "",
               warnings: list[str] = ()) -> None:  # type: ignore[assignment]
    """The certificate HTML; ``keywords`` go into its ``<meta name="keywords">``, ``warnings`` (:func:`notices`)
    under the title."""
    import jinja2

    env = jinja2.Environment(autoescape=True)
    path.write_text(env.from_string(HTML).render(title=title, sections=secs, figures=figures, keywords=keywords,
                                                 warnings=list(warnings)), encoding="utf-8")


def certificate_number(cert: Certifiable, lab: dict[str, Any], issued: dt.date) -> str:
    """``<prefix><issue date>-<8 hex digits>``, the digits the start of the SHA-256 of what the certificate is made of
    (the budget, the customer file with its tolerances and decision rule, the lab profile; canonical JSON): two
    certificates of one run that differ in any of them have different numbers, the same ones the same number."""
    import hashlib
    import json

    made_of = json.dumps({"budget": cert.budget, "customer": cert.customer, "lab": lab}, sort_keys=True, allow_nan=False,
                         separators=(",", ":"), default=str)
    return f"{lab['lab'].get('certificate_prefix', 'CAL-')}{issued:%Y%m%d}-{hashlib.sha256(made_of.encode()).hexdigest()[:8]}"


def write_certificate(cert: Certifiable, lab: dict[str, Any], out: str | Path, issued: dt.date | None = None) -> dict[str, Path]:
    """certificate.pdf and certificate.html of ``cert`` (checked: ``check_budget(doc).for_customer(customer)``) in
    ``out``; returns their paths."""
    import matplotlib

    matplotlib.use("Agg")
    budget = cert.budget
    issued = issued or dt.datetime.now(dt.timezone.utc).date()
    number = certificate_number(cert, lab, issued)
    secs = content(cert, lab, number, issued)
    rfig = residual_figure(budget)
    figures = {"budget": _png(budget_figure(budget)), "residuals": _png(rfig) if rfig is not None else ""}
    title = f"Calibration certificate {number}"
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"pdf": out / "certificate.pdf", "html": out / "certificate.html"}
    data = budget["data"]
    keywords = RUN_HASH_MARK + data["sha256"] if data["kind"] == "run_log" else ""
    write_pdf(paths["pdf"], secs, figures, title, keywords, notices(budget))
    write_html(paths["html"], secs, figures, title, keywords, notices(budget))
    return paths
