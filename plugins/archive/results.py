"""A calibration document as the archive keeps it: one row per reported quantity, with its uncertainties.

Formats read: ``multifov-calibration/1`` (``alpha``, ``beta``, ``<name>[<fov>]``, the extensions by key and
the structure angles ``<k>-><1>.<angle>`` in rad) and ``imu-calibration/1`` (its parameters by name; fixed
ones are left out): the keys of the uncertainty budget's measurands (docs/uncertainty.md). A calibration's
own entries carry the fit's σ only, which stands in for the combined uncertainty until a budget
(``metrostand-budget/1``) gives one: :func:`budget_uncertainty` is the one place that reads it.
"""
from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, replace
from typing import Any, Iterator

SENSOR_TYPES = {"multifov-calibration/1": "star_sensor", "imu-calibration/1": "imu"}
"""The device kind of a format's item, for a calibration registered without a run log (``--type`` overrides)."""
STAND_QUANTITIES = {"multifov-calibration/1": ("alpha", "beta")}
"""A format's quantities that are the stand's, not the sensor's: a multi-FOV calibration's α, β are the star
simulator's direction in the turntable's frame (docs/conventions.md §3), fitted with the sensor."""


@dataclass(frozen=True)
class Quantity:
    """A reported quantity: value in ``unit``; ``sigma`` the fit's (Type A); ``u`` the combined standard
    uncertainty (``u_source`` says where it came from); ``expanded`` = k·u at ~95 % when a budget gives it."""

    parameter: str
    value: float
    unit: str
    sigma: float | None
    u: float | None
    u_source: str
    expanded: float | None = None
    k: float | None = None

    def with_budget(self, measurand: dict[str, Any]) -> Quantity:
        u, big_u, k = budget_uncertainty(measurand)
        return replace(self, u=u, u_source="budget", expanded=big_u, k=k) if u is not None else self


def budget_uncertainty(measurand: dict[str, Any]) -> tuple[float | None, float | None, float | None]:
    """``(u, U, k)`` of a ``metrostand-budget/1`` measurand: combined standard uncertainty, expanded uncertainty
    at its coverage probability (95 %) and coverage factor."""
    return (_number(measurand.get("combined_standard_uncertainty")), _number(measurand.get("expanded_uncertainty")),
            _number(measurand.get("coverage_factor")))


def doc_hash(doc: dict[str, Any]) -> str:
    """SHA-256 of the document in canonical JSON (the same result from a run log and from its file hashes alike)."""
    return hashlib.sha256(json.dumps(doc, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def quantities(doc: dict[str, Any], budget: dict[str, Any] | None = None) -> list[Quantity]:
    """The reported quantities of a calibration document, with a budget's uncertainties where ``budget`` (a
    ``metrostand-budget/1`` document of this calibration) has the quantity (a KeyError: a format it does not read)."""
    reader = {"multifov-calibration/1": _multifov, "imu-calibration/1": _imu}[doc.get("format")]
    by_key = {m.get("key"): m for m in (budget or {}).get("measurands", [])}
    return [q.with_budget(by_key[q.parameter]) if q.parameter in by_key else q for q in reader(doc) if math.isfinite(q.value)]


def _quantity(name: str, entry: dict[str, Any], unit: str | None = None) -> Quantity:
    sigma = _number(entry.get("sigma"))
    return Quantity(name, float(entry["value"]), unit if unit is not None else str(entry.get("unit", "")), sigma, sigma, "sigma")


def _multifov(doc: dict[str, Any]) -> Iterator[Quantity]:
    params = doc.get("parameters", {})
    for key, entry in params.items():
        if key == "fovs":
            for fid, block in entry.items():
                yield from (_quantity(f"{name}[{fid}]", e) for name, e in block.items() if _is_entry(e) and e.get("fitted", True))
        elif key == "extensions":
            yield from (_quantity(name, e) for name, e in entry.items() if _is_entry(e))
        elif _is_entry(entry):
            yield _quantity(key, entry)
    for pair, block in doc.get("structure", {}).items():
        sigmas = block.get("euler_sigma_rad", {})
        for angle, value in block.get("euler_rad", {}).items():
            yield _quantity(f"{pair}.{angle}", {"value": value, "sigma": sigmas.get(angle)}, "rad")


def _imu(doc: dict[str, Any]) -> Iterator[Quantity]:
    for key, entry in doc.get("parameters", {}).items():
        if _is_entry(entry) and not entry.get("fixed", False):
            yield _quantity(key, entry)


def _is_entry(e: Any) -> bool:
    return isinstance(e, dict) and _number(e.get("value")) is not None


def _number(x: Any) -> float | None:
    return float(x) if isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) else None
