"""Verdicts: the outcome of every measurement, step and run (pass, fail, error, skipped), as OpenHTF and pytest.

- a **measurement** passes when every value of it lies in its limit's acceptance zone (core/limits.py; one
  without a limit is recorded and passes), fails otherwise (also when w = U leaves a value no acceptance zone);
  it is an *error* when its analysis raised or did not report it or a value is not a finite number or, under
  ``guard_band: U``, has no uncertainty, *skipped* when its step never ran (the run ended before) or the
  analysis reported it not applicable (``None``);
- where its producer reports them, each value carries its standard uncertainty u and coverage factor k: the
  verdict records U = k u beside the value (``uncertainty``), the table and JUnit show it ("U unknown" otherwise);
- a **step** (an analysis, or a step type that measures) takes its worst measurement's outcome, in the order
  error > fail > pass > skipped; an analysis that raised is an error;
- the **run** likewise over its steps; a run aborted or ended by a device fault is an error.

The run log holds each judged measurement on ``/verdict/measurement`` as it is judged and the whole verdict
(the unit under test, every measurement and step) on ``/verdict/run`` and in the metadata record ``verdict``
(docs/runlog.md). ``metrostand run`` prints :func:`table` and exits 6 on FAIL, 7 on ERROR (README).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Iterable, Mapping, Sequence

from .limits import Limit, two_digits, values_of

OUTCOMES = ("pass", "fail", "error", "skipped")
DEFAULT_K = 2.0  # coverage factor of a reported u without its k (about 95 % for a normal distribution)
_RANK = {"error": 3, "fail": 2, "pass": 1, "skipped": 0}


def worst(outcomes: Iterable[str]) -> str:
    """The outcome that decides a group: error > fail > pass > skipped (``skipped`` when empty)."""
    return max(outcomes, key=_RANK.__getitem__, default="skipped")


def _plain(value: Any) -> Any:
    """numpy values (``tolist``/``item``) and tuples as plain JSON values."""
    if hasattr(value, "tolist"):
        return value.tolist()
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


def json_values(value: Any) -> Any:
    """``value`` (an analysis result) as plain JSON values: numpy arrays and scalars as lists and numbers
    (:func:`_plain`), a NaN or infinite number as ``null`` (JSON has none; its measurements are judged before)."""
    value = _plain(value)
    if isinstance(value, dict):
        return {k: json_values(v) for k, v in value.items()}
    if isinstance(value, list):
        return [json_values(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


@dataclass
class MeasurementVerdict:
    """One measurement of one step: its value(s), limit, outcome and, when not passed, why (the worst value)."""

    name: str
    unit: str
    step_path: str
    outcome: str
    value: Any = None
    limit: Limit | None = None
    worst: str = ""  # label of the deciding value ("[2-3]"), "" for a scalar
    message: str = ""
    uncertainty: dict[str, Any] | None = None  # {"u", "k", "U"}, u and U like the value (None: unknown)

    def to_json(self) -> dict[str, Any]:
        return {"name": self.name, "unit": self.unit, "step_path": self.step_path, "outcome": self.outcome,
                "value": self.value, "uncertainty": self.uncertainty, "limit": self.limit.to_json() if self.limit else None,
                "worst": self.worst, "message": self.message}


def _number(v: Any) -> bool:
    return not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v)


def expanded(uncertainty: Mapping[str, Any] | None) -> tuple[dict[str, Any] | None, dict[str, float]]:
    """A reported ``{"u": like the value, "k": k}`` as recorded (``{"u", "k", "U"}``; None when absent) and U = k u
    by value label; a u that is not a finite number ≥ 0 is unknown (left out), as is a k that is not > 0."""
    if not uncertainty or uncertainty.get("u") is None:
        return None, {}
    k = _plain(uncertainty.get("k", DEFAULT_K))
    u = _plain(uncertainty["u"])
    if not _number(k) or k <= 0:
        return None, {}
    U = {label: k * x for label, x in values_of(u) if _number(x) and x >= 0}
    return {"u": json_values(u), "k": k, "U": json_values(_scaled(u, k))}, U


def _scaled(u: Any, k: float) -> Any:
    """k u, shaped like u (None where u is not a finite number ≥ 0: unknown)."""
    if isinstance(u, dict):
        return {key: _scaled(v, k) for key, v in u.items()}
    if isinstance(u, list):
        return [_scaled(v, k) for v in u]
    return k * u if _number(u) and u >= 0 else None


def _u_text(U: float | None, k: Any) -> str:
    return "U unknown" if U is None else f"U = {two_digits(U)} (k = {k:g})"


def judge(name: str, unit: str, value: Any, limit: Limit | None, step_path: str = "",
          uncertainty: Mapping[str, Any] | None = None) -> MeasurementVerdict:
    """The verdict of ``value`` (scalar, list or mapping label -> value) against ``limit`` (None: recorded only);
    ``uncertainty``: its producer's ``{"u": like the value, "k": k}`` (None: unknown)."""
    if value is None:
        return MeasurementVerdict(name, unit, step_path, "skipped", None, limit, message="not applicable (reported as none)")
    value = _plain(value)
    recorded, U = expanded(uncertainty)
    elements = list(values_of(value))
    for label, v in elements:
        if not _number(v):
            return MeasurementVerdict(name, unit, step_path, "error", value, limit, label, f"{name}{label} = {v!r} is not a finite number",
                                      recorded)
    if not elements:
        return MeasurementVerdict(name, unit, step_path, "error", value, limit, message=f"{name} has no values", uncertainty=recorded)
    if limit is None:
        return MeasurementVerdict(name, unit, step_path, "pass", value, uncertainty=recorded)
    unknown = [label for label, _ in elements if label not in U] if limit.by_u else []
    if unknown:
        return MeasurementVerdict(name, unit, step_path, "error", value, limit, unknown[0],
                                  f"{name}{unknown[0]}: U unknown, so guard band U cannot be applied (what measures it "
                                  "reported no uncertainty of this value)", recorded)
    margin, label, v = min((limit.margin(float(v), U.get(label)), label, v) for label, v in elements)
    u_text = f" ({_u_text(U[label], recorded['k'])})" if recorded and label in U else ""
    lo, hi = limit.acceptance(U.get(label))
    if lo > hi:  # w = U: more than half the tolerance zone (ILAC-G8 §4.2.2 leaves no value to accept)
        text = (f"{name}{label} = {v:.6g} {unit}{u_text}: 2U exceeds the tolerance zone {limit.describe()}, no value can be "
                "accepted — the measurement cannot show conformity (reduce its uncertainty: a longer record, more points)")
        return MeasurementVerdict(name, unit, step_path, "fail", value, limit, label, text, recorded)
    outcome = "pass" if margin >= 0 else "fail"
    zone = "inside" if outcome == "pass" else "outside"
    return MeasurementVerdict(name, unit, step_path, outcome, value, limit, label,
                              f"{name}{label} = {v:.6g} {unit}{u_text}, {zone} {limit.describe(U.get(label) if limit.by_u else None)}",
                              recorded)


@dataclass
class StepVerdict:
    step_path: str
    name: str  # the analysis (or step type)
    outcome: str
    message: str = ""

    def to_json(self) -> dict[str, Any]:
        return {"step_path": self.step_path, "name": self.name, "outcome": self.outcome, "message": self.message}


@dataclass
class Planned:
    """A step of the run that measures: where it is, what it is (analysis or step type), what it measures."""

    step_path: str
    name: str
    measurements: Sequence[Any]  # metrostand.hooks.Measurement


def planned_steps(messages: Sequence[Any], registry: Any) -> list[Planned]:
    """The measuring steps of a message stream: its analyses and the steps whose type declares measurements."""
    out: dict[str, Planned] = {}
    seen: set[str] = set()
    for m in messages:
        if m.command == "analysis":
            out.setdefault(m.step_path, Planned(m.step_path, m.args["name"], registry.analysis(m.args["name"]).measurements))
        elif m.step_path not in seen:
            seen.add(m.step_path)
            kind = m.step_path.rpartition(".")[2]
            declared = getattr(_step_type(registry, kind), "measurements", ())
            if declared:
                out[m.step_path] = Planned(m.step_path, kind, declared)
    return list(out.values())


def _step_type(registry: Any, kind: str) -> Any:
    from .registry import PluginError

    try:
        return registry.step_type(kind)
    except PluginError:
        return None


@dataclass
class Verdicts:
    """The verdicts of one run, filled in by the runner: ``limits`` by measurement name, the ``planned``
    measuring steps, the unit under test (``unit``: serial, where it came from, the device)."""

    limits: Mapping[str, Limit]
    planned: list[Planned]
    unit: dict[str, Any] = field(default_factory=dict)
    procedure: str = ""
    measurements: list[MeasurementVerdict] = field(default_factory=list)
    errors: dict[str, str] = field(default_factory=dict)  # step_path -> what went wrong
    ran: set[str] = field(default_factory=set)  # step paths that reported (measuring or not)
    ended: str = ""  # why the run ended early (abort, fault), "" when it completed

    def declared(self, step_path: str) -> Sequence[Any]:
        return next((p.measurements for p in self.planned if p.step_path == step_path), ())

    def record(self, step_path: str, values: Mapping[str, Any], uncertainties: Mapping[str, Any] | None = None
               ) -> list[MeasurementVerdict]:
        """Judge the values a step reported for its declared measurements (one it did not report is an error), with
        their uncertainties ({name: {"u", "k"}}) where reported."""
        self.ran.add(step_path)
        out = []
        for m in self.declared(step_path):
            if m.name in values:
                out.append(judge(m.name, m.unit, values[m.name], self.limits.get(m.name), step_path,
                                 (uncertainties or {}).get(m.name)))
            else:
                out.append(MeasurementVerdict(m.name, m.unit, step_path, "error", limit=self.limits.get(m.name),
                                              message=f"{m.name}: not reported by the step"))
        self.measurements += out
        return out

    def measure(self, step_path: str, name: str, value: Any, uncertainty: Mapping[str, Any] | None = None) -> MeasurementVerdict:
        """Judge one measurement a step's handler made (``Runner.measure``), with its ``{"u", "k"}`` if known."""
        self.ran.add(step_path)
        unit = next((m.unit for m in self.declared(step_path) if m.name == name), "")
        v = judge(name, unit, value, self.limits.get(name), step_path, uncertainty)
        self.measurements.append(v)
        return v

    def error(self, step_path: str, text: str) -> list[MeasurementVerdict]:
        """The step raised: each of its measurements is an error with ``text``."""
        self.errors[step_path] = text
        out = [MeasurementVerdict(m.name, m.unit, step_path, "error", limit=self.limits.get(m.name), message=text)
               for m in self.declared(step_path)]
        self.measurements += out
        return out

    def steps(self) -> list[StepVerdict]:
        """Every planned step's verdict; a step that did not run is skipped, with its measurements."""
        out = []
        for p in self.planned:
            mine = [v for v in self.measurements if v.step_path == p.step_path]
            if p.step_path in self.errors:
                out.append(StepVerdict(p.step_path, p.name, "error", self.errors[p.step_path]))
            elif not mine:
                ran = p.step_path in self.ran
                out.append(StepVerdict(p.step_path, p.name, "pass" if ran else "skipped",
                                       "" if ran else "not run" + (f" ({self.ended})" if self.ended else "")))
            else:
                outcome = worst(v.outcome for v in mine)
                failing = [v.message for v in mine if v.outcome == outcome and outcome in ("fail", "error")]
                out.append(StepVerdict(p.step_path, p.name, outcome, "; ".join(failing)))
        return out

    def skipped(self) -> list[MeasurementVerdict]:
        """The measurements of the planned steps that did not run."""
        done = self.ran | set(self.errors)
        return [MeasurementVerdict(m.name, m.unit, p.step_path, "skipped", limit=self.limits.get(m.name),
                                   message="not run" + (f" ({self.ended})" if self.ended else ""))
                for p in self.planned if p.step_path not in done for m in p.measurements]

    def outcome(self) -> str:
        if self.ended:
            return "error"
        steps = self.steps()
        return worst(s.outcome for s in steps) if steps else "pass"

    def to_json(self) -> dict[str, Any]:
        """The ``/verdict/run`` record."""
        return {"outcome": self.outcome(), "procedure": self.procedure, "ended": self.ended or None, "unit_under_test": self.unit,
                "steps": [s.to_json() for s in self.steps()],
                "measurements": [v.to_json() for v in self.measurements + self.skipped()]}

    def metadata(self) -> dict[str, str]:
        """The ``verdict`` metadata record (strings): outcome, serial, procedure, counts and what failed."""
        rec = self.to_json()
        counts = {o: sum(1 for v in rec["measurements"] if v["outcome"] == o) for o in OUTCOMES}
        bad = [f"{v['name']}{v['worst']}" for v in rec["measurements"] if v["outcome"] in ("fail", "error")]
        return {"outcome": rec["outcome"], "serial": str(self.unit.get("serial", "")), "procedure": self.procedure,
                **{o: str(n) for o, n in counts.items()}, "not_passed": ", ".join(bad)}


def _value_text(v: dict[str, Any]) -> str:
    value = v["value"]
    if value is None:
        return "—"
    if isinstance(value, (int, float)):
        return f"{value:.4g}"
    worst = dict(values_of(value)).get(v["worst"]) if v["worst"] else None
    n = sum(1 for _ in values_of(value))
    return f"{n} values" + (f", worst {v['worst']} = {worst:.4g}" if isinstance(worst, (int, float)) else "")


def uncertainty_text(v: Mapping[str, Any]) -> str:
    """U of a recorded measurement verdict's value (its worst one; without a worst the largest U), "U unknown"
    when its producer reported none, "—" without a value."""
    if v["value"] is None:
        return "—"
    unc = v.get("uncertainty")  # logs written before uncertainties have none
    if not unc:
        return "U unknown"
    found = {label: x for label, x in values_of(unc["U"]) if _number(x)}
    if v["worst"] in found:
        return _u_text(found[v["worst"]], unc["k"])
    return f"U ≤ {two_digits(max(found.values()))} (k = {unc['k']:g})" if found else "U unknown"


def measured_text(v: Mapping[str, Any]) -> str:
    """One line of a recorded measurement verdict: ``value 0.93 deg/h, U = 0.9 (k = 2), limit |x| ≤ 3 deg/h``."""
    limit = v["limit"]["text"] if v.get("limit") else "none"
    return f"value {_value_text(v)} {v['unit']}, {uncertainty_text(v)}, limit {limit}"


def table(record: Mapping[str, Any]) -> str:
    """The verdict table of a ``/verdict/run`` record, one line per measurement (its value with U beside it), then
    the run's verdict."""
    rows = [("measurement", "value", "unit", "limit", "outcome")]
    for v in record["measurements"]:
        limit = v["limit"]["text"] if v["limit"] else "—"
        value = _value_text(v) + ("" if v["value"] is None else f", {uncertainty_text(v)}")
        rows.append((v["name"], value, v["unit"], limit, v["outcome"].upper()))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in rows]
    for v in record["measurements"]:
        if v["outcome"] in ("fail", "error"):
            lines.append(f"{v['outcome'].upper()}: {v['message']} (step {v['step_path']})")
    judged = {v["step_path"] for v in record["measurements"]}
    for s in record.get("steps", ()):  # a step that measures nothing and failed (an analysis that raised)
        if s["outcome"] == "error" and s["step_path"] not in judged:
            lines.append(f"ERROR: {s['message']} (step {s['step_path']})")
    unit = record.get("unit_under_test") or {}
    serial = unit.get("serial") or "unidentified"
    lines.append(f"verdict: {record['outcome'].upper()} (unit under test {serial}"
                 + (f", {unit['source']}" if unit.get("source") else "") + ")"
                 + (f"; the run ended early: {record['ended']}" if record.get("ended") else ""))
    return "\n".join(lines)
