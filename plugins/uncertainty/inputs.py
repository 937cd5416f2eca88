"""Type B inputs of an uncertainty budget, as a stand file declares them (``uncertainty.inputs``, docs/uncertainty.md).

Each input has a distribution (JCGM 100 §4.3: normal with u or U and k, rectangular, triangular, arcsine
with half-width a), a unit, the quantity it perturbs (named by the analysis), how it varies over a run
(``per_point``, ``per_run``, ``harmonic`` in an axis angle) and its source. Values are kept in SI units
(rad, m/s², 1) inside; ``u`` is the standard uncertainty of one draw.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any, Iterable

import numpy as np

from metrostand.errors import UserError

UNITS = {"rad": 1.0, "mrad": 1e-3, "urad": 1e-6, "deg": math.pi / 180.0, "arcsec": math.pi / 648000.0,
         "1": 1.0, "ppm": 1e-6, "m/s^2": 1.0, "mGal": 1e-5}
SI_UNIT = {"rad": "rad", "mrad": "rad", "urad": "rad", "deg": "rad", "arcsec": "rad", "1": "1", "ppm": "1",
           "m/s^2": "m/s^2", "mGal": "m/s^2"}
DIVISOR = {"rectangular": math.sqrt(3.0), "triangular": math.sqrt(6.0), "arcsine": math.sqrt(2.0)}


@dataclass(frozen=True)
class TypeBInput:
    """One declared input. ``u`` standard uncertainty (SI), ``half_width`` (SI) for the bounded distributions,
    ``dof`` its degrees of freedom (``inf``: exactly known), ``where`` file:line of its declaration."""

    id: str
    quantity: str
    distribution: str
    u: float
    unit: str
    source: str
    half_width: float | None = None
    varies: str = "per_run"
    axis: str | None = None
    period_deg: float | None = None
    certificate: str = ""
    dof: float = math.inf
    declared: str = ""  # the value as written, for tables
    where: str = ""

    @property
    def si_unit(self) -> str:
        return SI_UNIT[self.unit]

    def scaled(self, factor: float) -> TypeBInput:
        """The same input with its uncertainty times ``factor`` (the sensitivity check of docs/uncertainty.md)."""
        hw = None if self.half_width is None else self.half_width * factor
        return replace(self, u=self.u * factor, half_width=hw)

    def sample(self, rng: np.random.Generator, size: int | tuple[int, ...]) -> np.ndarray:
        """Draws (SI) from the declared distribution, mean 0, standard deviation ``u``."""
        if self.distribution == "normal":
            return rng.normal(0.0, self.u, size)
        a = float(self.half_width)  # type: ignore[arg-type]
        if self.distribution == "rectangular":
            return rng.uniform(-a, a, size)
        if self.distribution == "triangular":
            return rng.triangular(-a, 0.0, a, size)
        return a * np.sin(rng.uniform(0.0, 2.0 * np.pi, size))  # arcsine

    def as_dict(self) -> dict[str, Any]:
        return {"id": self.id, "quantity": self.quantity, "distribution": self.distribution, "declared": self.declared,
                "standard_uncertainty": self.u, "unit": self.si_unit, "varies": self.varies, "axis": self.axis,
                "period_deg": self.period_deg, "dof": None if math.isinf(self.dof) else self.dof,
                "source": self.source, "certificate": self.certificate}


def from_entry(entry: dict[str, Any], where: str = "") -> TypeBInput:
    """A :class:`TypeBInput` from one schema-valid ``uncertainty.inputs`` entry; UserError (at ``where``) when
    the values do not fit the distribution."""
    dist, unit = entry["distribution"], entry["unit"]
    f = UNITS[unit]
    hw = entry.get("half_width")
    if dist == "normal":
        if "standard_uncertainty" in entry:
            u, declared = entry["standard_uncertainty"] * f, f"u = {entry['standard_uncertainty']:g} {unit}"
        elif "expanded_uncertainty" in entry and "coverage_factor" in entry:
            u = entry["expanded_uncertainty"] / entry["coverage_factor"] * f
            declared = f"U = {entry['expanded_uncertainty']:g} {unit} (k = {entry['coverage_factor']:g})"
        else:
            raise input_error(where, f"input {entry['id']}: a normal distribution needs standard_uncertainty, or "
                       "expanded_uncertainty with coverage_factor")
        hw = None
    else:
        if hw is None:
            raise input_error(where, f"input {entry['id']}: a {dist} distribution needs half_width")
        u, declared = hw * f / DIVISOR[dist], f"±{hw:g} {unit} ({dist})"
        hw = hw * f
    varies = entry.get("varies", "per_run")
    if varies == "harmonic" and "period_deg" not in entry:
        raise input_error(where, f"input {entry['id']}: a harmonic input needs period_deg")
    return TypeBInput(entry["id"], entry["quantity"], dist, float(u), unit, entry["source"], hw, varies, entry.get("axis"),
                      entry.get("period_deg"), entry.get("certificate", ""), float(entry.get("dof", math.inf)),
                      declared, where)


def input_error(where: str, what: str, hint: str = "see docs/uncertainty.md for the fields of an input") -> UserError:
    """The UserError of an input declared at ``where`` (``file:line:col``, as :class:`TypeBInput` holds it)."""
    file, _, rest = where.partition(":")
    line, _, col = rest.partition(":")
    return UserError(what, file=file or None, line=int(line) if line else None, col=int(col) if col else None, hint=hint)


def stand_inputs(stand: Any, known: Iterable[str]) -> list[TypeBInput]:
    """The Type B inputs of a loaded stand (:class:`metrostand.stand.StandSpec`); an input whose quantity is
    not in ``known`` (what the analysis can propagate) is a UserError naming its line."""
    section = stand.data.get("uncertainty") or {}
    known = tuple(known)
    out, seen = [], set()
    for i, entry in enumerate(section.get("inputs", [])):
        line, col = stand.marks.at(("uncertainty", "inputs", i))
        where = f"{stand.path}:{line}:{col}"
        if entry["quantity"] not in known:
            line, col = stand.marks.at(("uncertainty", "inputs", i, "quantity"))
            raise UserError(f"input {entry['id']}: quantity {entry['quantity']!r} is not one this data's analysis "
                            f"propagates (known: {', '.join(known)})", file=stand.path, line=line, col=col,
                            hint="name one of the known quantities")
        if entry["id"] in seen:
            raise UserError(f"input id {entry['id']!r} appears twice", file=stand.path, line=line, col=col,
                            hint="give every input its own id")
        seen.add(entry["id"])
        out.append(from_entry(entry, where))
    if not out:
        raise UserError("the stand declares no Type B inputs (uncertainty.inputs)", file=stand.path,
                        hint="add an uncertainty: {inputs: [...]} section (docs/uncertainty.md)")
    return out
