"""A sensor's calibrations over time: per parameter, the change since the previous calibration in units of
the standard uncertainty of that difference, flagged beyond k = 2.

For calibrations i−1 and i of a parameter with values x and fit standard deviations σ (Type A, independent
calibrations), ``z_i = (x_i − x_{i−1}) / sqrt(σ_i² + σ_{i−1}²)``; ``|z_i| > 2`` is flagged. Like with like: the
fit's σ on both sides, whether or not a budget gave a calibration its combined uncertainty u (shown beside):
a budget's Type B inputs (the local g, the table's accuracy) are the same for the calibrations on one stand and
cancel in a change, and a σ on one side with a u on the other compares unlike quantities. Each comparison at
k = 2 has a false-alarm probability of 4.6 % for normal errors, so a history of many parameters shows some flags
by chance (docs/archive.md).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any

from metrostand.errors import UserError

from .models import Calibration, Sensor
from .results import STAND_QUANTITIES

K_FLAG = 2.0


@dataclass(frozen=True)
class Entry:
    """One calibration's value of a parameter, with the change since the previous one (``None`` for the first)."""

    calibration: int
    when: datetime
    value: float
    u: float | None
    u_source: str
    unit: str
    delta: float | None
    z: float | None  # the change in units of the fit σ of both calibrations (the module docstring)
    sigma: float | None = None
    of_stand: bool = False  # a quantity of the stand, not of the sensor (results.STAND_QUANTITIES)

    @property
    def beyond(self) -> bool:
        """The change is beyond k = 2."""
        return self.z is not None and abs(self.z) > K_FLAG

    @property
    def flagged(self) -> bool:
        """A change of the sensor beyond k = 2 (the stand's quantities are not the sensor's: never flagged)."""
        return self.beyond and not self.of_stand


@dataclass
class History:
    sensor: Sensor
    calibrations: list[Calibration]
    parameters: dict[str, list[Entry]]
    stands: dict[int, str | None] = field(default_factory=dict)  # calibration id -> its run log's stand (None: no run log)

    def flags(self) -> list[tuple[str, Entry]]:
        return [(p, e) for p, entries in self.parameters.items() for e in entries if e.flagged]

    def stand_moves(self) -> list[tuple[str, Entry]]:
        """The stand's quantities that changed beyond k = 2 (not flagged: they are not the sensor's)."""
        return [(p, e) for p, entries in self.parameters.items() for e in entries if e.of_stand and e.beyond]

    def stand_changes(self) -> list[tuple[int, int]]:
        """(previous, next) ids of consecutive calibrations whose run logs name different stands."""
        ids = [c.id for c in self.calibrations]
        return [(a, b) for a, b in zip(ids, ids[1:]) if self.stands.get(a) and self.stands.get(b) and self.stands[a] != self.stands[b]]


def find_sensor(session: Any, serial: str, sensor_type: str | None = None) -> Sensor:
    """The archived sensor of ``serial`` (and of device kind ``sensor_type``, needed when the serial names several)."""
    of_serial = session.query(Sensor).filter_by(serial=serial).all()
    rows = [s for s in of_serial if s.type == sensor_type] if sensor_type else of_serial
    if of_serial and not rows:
        types = ", ".join(sorted(s.type for s in of_serial))
        raise UserError(f"--type {sensor_type}: no sensor of that type with serial {serial!r} in the archive (its types: {types})",
                        hint="give --type one of those, or leave it out")
    if not rows:
        known = ", ".join(sorted(s.serial for s in session.query(Sensor))) or "none"
        raise UserError(f"no sensor with serial {serial!r} in the archive (known: {known})",
                        hint="register its runs or calibrations first: metrostand archive add FILE")
    if len(rows) > 1:
        raise UserError(f"serial {serial!r} names {len(rows)} sensors ({', '.join(s.type for s in rows)})", hint="say which with --type")
    return rows[0]


def history(session: Any, sensor: Sensor) -> History:
    """Every parameter's series over the sensor's calibrations, oldest first."""
    cals = sorted(session.query(Calibration).filter_by(sensor_id=sensor.id), key=lambda c: (_naive(c.calibrated_at), c.id))
    series: dict[str, list[Entry]] = {}
    for cal in cals:
        for r in sorted(cal.results, key=lambda r: r.parameter):
            prev = series.setdefault(r.parameter, [])
            delta = z = None
            if prev:
                last = prev[-1]
                delta = r.value - last.value
                if r.sigma is not None and last.sigma is not None and (r.sigma > 0 or last.sigma > 0):
                    z = delta / math.hypot(r.sigma, last.sigma)
            prev.append(Entry(cal.id, cal.calibrated_at, r.value, r.u, r.u_source, r.unit or "", delta, z, r.sigma,
                              r.parameter in STAND_QUANTITIES.get(cal.format, ())))
    return History(sensor, cals, series, {c.id: c.run.stand if c.run is not None else None for c in cals})


def _naive(t: datetime) -> datetime:
    """Compare times from SQLite (naive, UTC) and PostgreSQL (aware) alike."""
    return t.replace(tzinfo=None) if t.tzinfo else t


def plot(entries: list[Entry], parameter: str, out: Any, fmt: str = "png") -> None:
    """The trend of one parameter: value ± 2u per calibration (the flagged ones in red), to a path or file object."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.4, 3.2), dpi=100, layout="constrained")
    ax = fig.add_subplot()
    xs = list(range(1, len(entries) + 1))
    errs = [K_FLAG * e.u if e.u is not None else 0.0 for e in entries]
    ax.errorbar(xs, [e.value for e in entries], yerr=errs, fmt="o-", color="tab:blue", capsize=3, label="value ± 2u")
    bad = [(x, e.value) for x, e in zip(xs, entries) if e.flagged]
    if bad:
        ax.plot(*zip(*bad), "o", color="tab:red", markersize=10, fillstyle="none", label="change > 2u")
    ax.set_xticks(xs, [f"#{e.calibration}\n{_naive(e.when):%Y-%m-%d}" for e in entries], fontsize=7)
    ax.set_title(parameter, fontsize=9)
    ax.set_ylabel(entries[0].unit if entries else "")
    ax.legend(fontsize=7)
    fig.savefig(out, format=fmt)


def plot_all(h: History, folder: Path) -> list[Path]:
    """One PNG per parameter in ``folder`` (``<parameter>.png``)."""
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for parameter, entries in h.parameters.items():
        path = folder / f"{parameter.replace('/', '_')}.png"
        plot(entries, parameter, path)
        paths.append(path)
    return paths
