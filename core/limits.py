"""Limits on measurements and the decision rules that judge them (ILAC-G8:2019).

A procedure puts limits on the measurements its analyses and steps declare
(:class:`~metrostand.hooks.Measurement`), inline (``limits:``) or from a data sheet file (``datasheet:``,
schema ``schemas/datasheet.schema.json``; inline entries override the data sheet's):

``{min: a, max: b}`` (either alone too), ``{max_abs: m}`` (|x| ≤ m) or ``{within: [v, t]}`` (v − t ≤ x ≤ v + t),
each with the ``unit`` it is written in (it must be the measurement's declared unit) and optionally a
``guard_band`` with its ``decision_rule`` named: a fixed w ≥ 0 in that unit, or ``U``: w is each value's own
expanded uncertainty U = k u (ILAC-G8 §4.2.2 with w = U; only for a measurement whose producer declares its
uncertainty, :attr:`~metrostand.hooks.Measurement.uncertainty`):

- ``simple_acceptance`` (the default; no guard band): pass when the value lies in the tolerance zone,
  its limits included (ILAC-G8 §4.2.1, w = 0);
- ``guarded_acceptance``: pass only inside the acceptance zone, the tolerance zone narrowed by w at
  each finite limit, so that a value within w of a limit fails (ILAC-G8 §4.2.2, binary statement). With
  w = U a U so large that no acceptance zone is left (2U above a two-sided zone's width) fails: such a
  measurement cannot show conformity (docs/verdicts.md).

A measurement with several values (``shape`` not scalar: a list, or a mapping label → value) passes when
every value does; the verdict names the worst one.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Mapping

from .validation import Issue, Marks, ValidationFailed, load_schema, load_validated, schema_issues

RULES = ("simple_acceptance", "guarded_acceptance")
BY_U = "U"  # guard_band: U, w = the value's expanded uncertainty


@dataclass(frozen=True)
class Limit:
    """A limit on measurement ``name``: tolerance zone [low, high] (None: open), in ``unit``; ``guard_band``: the
    fixed w, or with ``by_u`` w = each value's expanded uncertainty U; ``where``: ``FILE:LINE`` of its entry."""

    name: str
    unit: str
    low: float | None
    high: float | None
    rule: str = "simple_acceptance"
    guard_band: float = 0.0
    where: str = ""
    by_u: bool = False

    def band(self, U: float | None = None) -> float:
        """w: the fixed guard band, or (``by_u``) the value's expanded uncertainty ``U`` (ValueError when None)."""
        if not self.by_u:
            return self.guard_band
        if U is None:
            raise ValueError(f"guard band U: the expanded uncertainty of {self.name} is unknown")
        return U

    def acceptance(self, U: float | None = None) -> tuple[float, float]:
        """The acceptance zone: the tolerance zone narrowed by w (:meth:`band`) at each finite limit; empty
        (low above high) when w is more than half a two-sided zone."""
        w = self.band(U)
        lo = -math.inf if self.low is None else self.low + w
        hi = math.inf if self.high is None else self.high - w
        return lo, hi

    def accepts(self, value: float, U: float | None = None) -> bool:
        lo, hi = self.acceptance(U)
        return lo <= value <= hi

    def margin(self, value: float, U: float | None = None) -> float:
        """Distance (in ``unit``) from ``value`` to the nearer acceptance limit: ≥ 0 inside, < 0 outside (and
        always < 0 when there is no acceptance zone)."""
        lo, hi = self.acceptance(U)
        return min(value - lo, hi - value)

    def describe(self, U: float | None = None) -> str:
        """``-1 ≤ x ≤ 1 arcsec``; with a guard band ``x ≤ 1 arcsec, guard band 0.2: accept x ≤ 0.8``; with w = U
        ``x ≤ 3 deg/h, guard band U`` and, given ``U``, ``guard band U = 0.93: accept x ≤ 2.07``."""
        text = _interval(self.low, self.high) + f" {self.unit}"
        if self.rule == "simple_acceptance":
            return text
        if self.by_u and U is None:
            return f"{text}, guard band U"
        lo, hi = self.acceptance(U)
        band = f"U = {two_digits(U)}" if self.by_u else f"{self.guard_band:g}"
        if lo > hi:
            return f"{text}, guard band {band}: no acceptance zone"
        return f"{text}, guard band {band}: accept {_interval(None if self.low is None else lo, None if self.high is None else hi)}"

    def to_json(self) -> dict[str, Any]:
        """The limit as the run log records it; ``acceptance`` null for w = U (each value's is its verdict's)."""
        return {"unit": self.unit, "low": self.low, "high": self.high, "decision_rule": self.rule,
                "guard_band": BY_U if self.by_u else self.guard_band, "acceptance": None if self.by_u else list(self.acceptance()),
                "text": self.describe(), "where": self.where}


def two_digits(U: float) -> str:
    """U to two significant digits, a trailing zero kept (JCGM 100 §7.2.6): 0.88, 8.0, 0.030, 29, 120."""
    if not U or not math.isfinite(U):
        return f"{U:g}"
    places = 1 - math.floor(math.log10(abs(U)))
    return f"{round(U, places):.{max(0, places)}f}" if places <= 8 else f"{U:.1e}"


def _interval(low: float | None, high: float | None) -> str:
    if low is not None and high is not None:
        return f"{low:g} ≤ x ≤ {high:g}"
    return f"x ≥ {low:g}" if low is not None else f"x ≤ {high:g}"


def _zone(entry: Mapping[str, Any]) -> tuple[float | None, float | None, str]:
    """(low, high, problem) of one limit entry (problem empty when it is well formed)."""
    forms = [k for k in ("within", "max_abs") if k in entry] + (["min/max"] if {"min", "max"} & set(entry) else [])
    if len(forms) != 1:
        return None, None, ("give exactly one of {min, max}, {max_abs} or {within: [value, tolerance]}"
                            + (f", not {' and '.join(forms)}" if forms else ""))
    if "within" in entry:
        v, t = entry["within"]
        if t < 0:
            return None, None, f"within: the tolerance must not be negative, got {t:g}"
        return v - t, v + t, ""
    if "max_abs" in entry:
        m = entry["max_abs"]
        return (-m, m, "") if m >= 0 else (None, None, f"max_abs must not be negative, got {m:g}")
    lo, hi = entry.get("min"), entry.get("max")
    if lo is not None and hi is not None and lo > hi:
        return None, None, f"min {lo:g} is above max {hi:g}"
    return lo, hi, ""


def parse_limits(entries: Mapping[str, Any], marks: Marks, base: tuple) -> tuple[dict[str, Limit], list[Issue]]:
    """Limits of a ``limits:`` mapping found at ``base`` in a file, with located issues."""
    schema = load_schema("datasheet.schema.json")["$defs"]["limit"]
    limits: dict[str, Limit] = {}
    issues: list[Issue] = []
    for name, entry in entries.items():
        path = base + (name,)
        found = schema_issues(entry, schema, marks, path)
        if found:
            issues += found
            continue
        low, high, problem = _zone(entry)
        rule, by_u = entry.get("decision_rule", "simple_acceptance"), entry.get("guard_band") == BY_U
        band = 0.0 if isinstance(entry.get("guard_band"), str) else float(entry.get("guard_band", 0.0))
        if not problem and isinstance(entry.get("guard_band"), str) and not by_u:
            issues.append(marks.issue(path + ("guard_band",), f"guard_band {entry['guard_band']!r} is neither a number nor U — "
                                      f"give w in the limit's unit ({entry['unit']}) or U (each value's expanded uncertainty)"))
            continue
        if not problem and not all(math.isfinite(v) for v in (low, high, band) if v is not None):
            problem = "a limit and its guard band must be finite numbers (leave a side out for no limit there)"
        elif not problem and "guard_band" in entry and "decision_rule" not in entry:
            problem = "a guard band needs its decision rule named: decision_rule: guarded_acceptance (ILAC-G8)"
        elif not problem and rule == "guarded_acceptance" and "guard_band" not in entry:
            problem = "decision_rule guarded_acceptance needs a guard_band (in the limit's unit)"
        elif not problem and rule == "simple_acceptance" and (band or by_u):
            problem = "simple_acceptance has no guard band: drop guard_band or name decision_rule: guarded_acceptance"
        line, _ = marks.at(path, key=True)
        limit = Limit(str(name), entry["unit"], low, high, rule, band, f"{marks.file}:{line}", by_u)
        if not problem and not by_u:
            lo, hi = limit.acceptance()
            if lo > hi:
                problem = f"the guard band {band:g} {limit.unit} leaves no acceptance zone inside {limit.describe()}"
        if problem:
            issues.append(marks.issue(path, problem, key=True))
        else:
            limits[str(name)] = limit
    return limits, issues


def load_datasheet(path: Path) -> tuple[dict[str, Limit], Marks]:
    """The limits of a data sheet file (raises ValidationFailed with file:line issues)."""
    data, marks, _ = load_validated(path, "datasheet.schema.json")
    limits, issues = parse_limits(data.get("limits") or {}, marks, ("limits",))
    if issues:
        raise ValidationFailed(issues)
    return limits, marks


def check_against(limits: Mapping[str, Limit], declared: Mapping[str, Any], located: Mapping[str, tuple[Marks, tuple]]
                  ) -> list[Issue]:
    """Issues of limits on measurements nobody declares, written in another unit than the declared one, or with
    ``guard_band: U`` on a measurement whose producer declares no uncertainty.

    ``declared``: measurement name -> :class:`~metrostand.hooks.Measurement`; ``located``: limit name ->
    (marks of its file, its JSON path there)."""
    issues = []
    known = ", ".join(sorted(declared)) or "none"
    for name, limit in limits.items():
        marks, path = located[name]
        m = declared.get(name)
        if m is None:
            issues.append(marks.issue(path, f"limit on an unknown measurement {name!r}: the procedure's analyses and steps "
                                            f"measure {known}", key=True))
        elif m.unit != limit.unit:
            issues.append(marks.issue(path + ("unit",), f"unit mismatch: {name} is measured in {m.unit!r}, the limit is "
                                                        f"in {limit.unit!r} — write the limit in {m.unit!r}"))
        elif limit.by_u and not m.uncertainty:
            issues.append(marks.issue(path + ("guard_band",), f"guard_band U: {name} has no uncertainty (what measures it "
                                                              f"declares none) — give a fixed guard band in {m.unit!r} or "
                                                              "decision_rule simple_acceptance"))
    return issues


def values_of(value: Any, label: str = "") -> Iterable[tuple[str, Any]]:
    """(label, scalar) of every value of a measurement: a scalar, a list (``[i]``) or a mapping (``[key]``)."""
    if isinstance(value, Mapping):
        for k, v in value.items():
            yield from values_of(v, f"{label}[{k}]")
    elif isinstance(value, (list, tuple)):
        for i, v in enumerate(value):
            yield from values_of(v, f"{label}[{i}]")
    else:
        yield label, value


def declared_measurements(steps: list[Any], registry: Any) -> dict[str, Any]:
    """What a procedure's steps measure, by name: its analyses' and its measuring step types' declarations
    (nested steps included)."""
    from .registry import PluginError

    out: dict[str, Any] = {}
    for step in steps:
        (kind, body), = step.items()
        body = body if isinstance(body, dict) else {}
        try:
            st = registry.step_type(kind)
            found = list(st.measurements)
            if kind == "analysis" and isinstance(body.get("name"), str):
                found += list(registry.analysis(body["name"]).measurements)
        except PluginError:  # reported by the step checks
            continue
        out.update({m.name: m for m in found})
        for key, sub in st.schema.get("properties", {}).items():
            if sub.get("x-steps") and isinstance(body.get(key), list):
                out.update(declared_measurements(body[key], registry))
    return out


def procedure_limits(data: Mapping[str, Any], marks: Marks, base_dir: Path, registry: Any) -> tuple[dict[str, Limit], list[Issue]]:
    """The limits of a procedure: its data sheet's (``datasheet``, relative to ``base_dir``), overridden by its own
    ``limits``; issues for bad entries, unknown measurements and unit mismatches, located in the file that has them."""
    limits: dict[str, Limit] = {}
    located: dict[str, tuple[Marks, tuple]] = {}
    issues: list[Issue] = []
    if data.get("datasheet"):
        sheet = Path(data["datasheet"])
        sheet = sheet if sheet.is_absolute() else base_dir / sheet
        if not sheet.is_file():
            issues.append(marks.issue(("datasheet",), f"no data sheet file {sheet}"))
        else:
            try:
                found, sheet_marks = load_datasheet(sheet)
                limits.update(found)
                located.update({n: (sheet_marks, ("limits", n)) for n in found})
            except ValidationFailed as exc:
                issues += exc.issues
    own, own_issues = parse_limits(data.get("limits") or {}, marks, ("limits",))
    issues += own_issues
    limits.update(own)
    located.update({n: (marks, ("limits", n)) for n in own})
    issues += check_against(limits, declared_measurements(data.get("steps") or [], registry), located)
    return limits, issues
