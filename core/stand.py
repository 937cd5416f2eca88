"""Stand files: load and validate them, and build their devices through the plugin registry.

A stand file names its ``devices`` (``{kind, plugin, settings, connection}`` each; a device's role
comes from its plugin's :class:`~metrostand.hooks.DeviceKind`), per-stage ``safety`` limits (deg,
deg/s) and ``nominal: {<key>: ...}``: nominal values, one section per analysis that reads them,
validated by the schema that analysis supplies (:class:`~metrostand.hooks.NominalSection`). A section
found under its analysis' ``legacy_key`` at the top level is read as that section, with a
:class:`DeprecatedStandKey` warning saying how to rewrite the file. A stand whose devices are all
simulated runs on one :class:`SimClock`; otherwise on wall time.
"""
from __future__ import annotations

import math
import warnings
from contextlib import contextmanager
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Callable, Iterator, Mapping

from .clock import Clock, SimClock, WallClock
from .devices import AxisLimits, Device, LightSource, RotaryStage, Sensor
from .errors import PluginBug, UserError
from .hooks import DeviceContext
from .peers import PeerView
from .status import DeviceError
from .transport.emulation import fault_issues
from .validation import Marks, ValidationFailed, in_file_order, load_schema, load_yaml, load_yaml_text, nonfinite_issues, schema_issues



class DeprecatedStandKey(FutureWarning):
    """A stand file uses a key that has a newer form (the message says which)."""


@dataclass
class StandSpec:
    path: Path
    text: str
    data: dict[str, Any]
    marks: Marks
    kinds: dict[str, Any] = field(default_factory=dict)  # device name -> DeviceKind
    providers: dict[str, str] = field(default_factory=dict)  # device name -> the plugin of its kind ("plugin acme (...)")

    @property
    def name(self) -> str:
        return self.data["name"]

    @property
    def devices(self) -> dict[str, dict[str, Any]]:
        return self.data["devices"]

    @property
    def simulated(self) -> bool:
        return all(k.simulated for k in self.kinds.values())

    def role(self, device: str) -> str:
        """What the device is used as (its kind's declared role; for a device whose plugin is unknown, its kind)."""
        kind = self.kinds.get(device)
        return kind.device_role if kind is not None else self.devices[device]["kind"]

    def plugin_of(self, device: str, what: str) -> str:
        """``what`` of ``device`` said with its plugin, for an error of plugin code: ``plugin P (DIST V), device
        'NAME' (KIND/PLUGIN), WHAT``."""
        dev = self.devices[device]
        provider = self.providers.get(device) or f"plugin {dev['plugin']}"
        return f"{provider}, device {device!r} ({dev['kind']}/{dev['plugin']}), {what}"

    def names_of(self, role: str) -> list[str]:
        return [n for n in self.devices if self.role(n) == role]

    def device_of(self, role: str, name: str | None) -> str:
        """``name`` if it is a device of ``role``; with ``name=None`` the stand's only such device."""
        names = self.names_of(role)
        if name is not None:
            if name not in names:
                raise LookupError(f"no {role} device {name!r} in stand {self.name!r} (its {role}s: {', '.join(names) or 'none'})")
            return name
        if len(names) != 1:
            raise LookupError(f"stand {self.name!r} has {len(names)} {role} devices ({', '.join(names)}): name one")
        return names[0]

    def unit_device(self) -> str | None:
        """The device that is the unit under test: ``unit_under_test``, else the only one neither stage nor light."""
        if self.data.get("unit_under_test"):
            return self.data["unit_under_test"]
        others = [n for n in self.devices if self.role(n) not in ("stage", "light")]
        return others[0] if len(others) == 1 else None

    def nominal(self, key: str) -> dict[str, Any]:
        """The stand's nominal section ``key`` (``{}`` when the file has none)."""
        return (self.data.get("nominal") or {}).get(key) or {}

    def safety_limits(self, stage: str) -> dict[str, dict[str, float]]:
        return (self.data.get("safety") or {}).get(stage, {})


def load_stand(path: str | Path, registry: Any, text: str | None = None) -> StandSpec:
    """Load and validate a stand file: schema, plugin names, each device's settings against its plugin's schema.

    Every problem is reported at once: a device whose entry breaks the file schema still has its plugin
    looked up and its settings checked, as far as its ``kind`` and ``plugin`` are strings.
    """
    from .registry import PluginError

    path = Path(path)
    if text is None:
        data, marks, text = load_yaml(path)
    else:
        data, marks = load_yaml_text(text, str(path))
    issues = nominal_issues(data, registry, marks, path)
    issues += schema_issues(data, load_schema("stand.schema.json"), marks) + nonfinite_issues(data, marks)
    spec = StandSpec(path, text, data, marks)
    devices = data.get("devices") if isinstance(data, dict) else None
    for name, dev in (devices.items() if isinstance(devices, dict) else ()):
        if not (isinstance(dev, dict) and isinstance(dev.get("kind"), str) and isinstance(dev.get("plugin"), str)):
            continue  # the file schema has said what is wrong with it
        try:
            kind = registry.device_kind(dev["kind"], dev["plugin"])
        except PluginError as exc:
            issues.append(marks.issue(("devices", name, "plugin"), str(exc)))
            continue
        spec.kinds[name] = kind
        provider = getattr(registry, "provider", None)
        if provider is not None:
            spec.providers[name] = provider("device_kinds", f"{dev['kind']}/{dev['plugin']}")
        settings = dev.get("settings", {})
        if isinstance(settings, dict):
            issues += schema_issues(settings, kind.settings_schema, marks, ("devices", name, "settings"))
            issues += fault_issues(settings.get("emulator"), marks, ("devices", name, "settings", "emulator"))
    safety = data.get("safety") if isinstance(data, dict) else None
    for stage in (safety if isinstance(safety, dict) else {}):
        if not isinstance(devices, dict) or stage not in devices:
            known = ", ".join(devices) if isinstance(devices, dict) else "none"
            issues.append(marks.issue(("safety", stage), f"unknown device {stage!r} (devices: {known})", key=True))
    uut = data.get("unit_under_test") if isinstance(data, dict) else None
    if isinstance(uut, str) and isinstance(devices, dict) and uut not in devices:
        issues.append(marks.issue(("unit_under_test",), f"unknown device {uut!r} (devices: {', '.join(devices)})"))
    if issues:
        raise ValidationFailed(in_file_order(issues))
    return spec


def nominal_issues(data: Any, registry: Any, marks: Marks, path: Path) -> list:
    """Check each ``nominal`` section against its analysis' schema; move a legacy top-level section into ``nominal``."""
    if not isinstance(data, dict):
        return []
    sections = registry.nominal_sections()
    issues, moved = [], set()
    for sec in sections.values():
        if not sec.legacy_key or sec.legacy_key not in data:
            continue
        line, _ = marks.at((sec.legacy_key,), key=True)
        if sec.key in (data.get("nominal") or {}):
            issues.append(marks.issue((sec.legacy_key,), f"both {sec.legacy_key} and nominal.{sec.key}: keep nominal.{sec.key}", key=True))
            continue
        warnings.warn(f"{path}:{line}: {sec.legacy_key} is deprecated: write it as 'nominal: {{{sec.key}: ...}}' "
                      f"(the same block, indented under nominal.{sec.key})", DeprecatedStandKey, stacklevel=3)
        issues += schema_issues(data[sec.legacy_key], sec.schema, marks, (sec.legacy_key,))
        nominal = data["nominal"] = dict(data.get("nominal") or {})
        nominal[sec.key] = data.pop(sec.legacy_key)
        moved.add(sec.key)
    nominal = data.get("nominal")
    for key, value in (nominal.items() if isinstance(nominal, dict) else ()):
        sec = sections.get(key)
        if sec is None:
            known = ", ".join(sorted(sections)) or "none"
            issues.append(marks.issue(("nominal", key), f"no installed analysis reads nominal values {key!r} (known: {known})", key=True))
        elif key not in moved:
            issues += schema_issues(value, sec.schema, marks, ("nominal", key))
    return issues


def suspect_values(spec: StandSpec, registry: Any) -> list:
    """The issues (``SUSPECT: ...`` at their file:line:col) each nominal section's ``suspect`` finds in a loaded stand."""
    issues = []
    for key, value in (spec.data.get("nominal") or {}).items():
        sec = registry.nominal_sections().get(key)
        if sec is not None and sec.suspect is not None and isinstance(value, dict):
            issues += [spec.marks.issue(("nominal", key, *path), f"SUSPECT: {text}") for path, text in sec.suspect(value)]
    return in_file_order(issues)


@dataclass
class Stand:
    """The built devices of a stand, their clock and roles."""

    spec: StandSpec
    clock: Clock
    devices: dict[str, Any]
    seed: int
    contexts: list[DeviceContext] = field(default_factory=list)

    def of(self, role: str) -> dict[str, Any]:
        return {n: d for n, d in self.devices.items() if self.spec.role(n) == role}

    def limits(self, stage: str) -> dict[str, AxisLimits]:
        """The stage's effective limits: its own, narrowed by the stand file's ``safety`` block."""
        return effective_limits(getattr(self.devices[stage], "limits", {}), self.spec.safety_limits(stage))

    def close(self) -> None:
        """Close every device, then run what their factories registered (``DeviceContext.on_close``:
        emulators they started). Every step runs even when an earlier one fails; the first failure is
        raised at the end."""
        steps = [dev.close for dev in reversed(list(self.devices.values())) if getattr(dev, "close", None)]
        steps += [cb for ctx in reversed(self.contexts) for cb in reversed(ctx.on_close)]
        first: BaseException | None = None
        for step in steps:
            try:
                step()
            except Exception as exc:  # noqa: BLE001 - teardown goes on
                first = first or exc
        if first is not None:
            raise first


def effective_limits(own: dict[str, AxisLimits], safety: dict[str, dict[str, float]]) -> dict[str, AxisLimits]:
    """Per axis the narrower of a device's limits and the safety block's (min of maxima, max of minima); an axis is
    ``continuous`` (no position limits in rate segments) only if the safety block says so."""
    out = {}
    for axis in set(own) | set(safety):
        lim = own.get(axis, AxisLimits())
        s = safety.get(axis, {})
        out[axis] = AxisLimits(
            min_deg=_narrower(max, lim.min_deg, s.get("min_deg", lim.min_deg)),
            max_deg=_narrower(min, lim.max_deg, s.get("max_deg", lim.max_deg)),
            max_rate_deg_s=_narrower(min, lim.max_rate_deg_s, s.get("max_rate_deg_s", lim.max_rate_deg_s)),
            max_accel_deg_s2=_narrower(min, lim.max_accel_deg_s2, s.get("max_accel_deg_s2", lim.max_accel_deg_s2)),
            continuous=bool(s.get("continuous", False)),
        )
    return out


def _narrower(pick: Callable[[float, float], float], own: float, safety: float) -> float:
    """``pick`` (min or max) of two limits, NaN if either is NaN: ``min(60, nan)`` is 60 but ``min(nan, 60)`` NaN, and
    a NaN limit must not vanish (the plan refuses every target against it, :meth:`AxisLimits.contains`)."""
    return math.nan if math.isnan(own) or math.isnan(safety) else pick(own, safety)


def build_stand(spec: StandSpec, seed: int, *, record_bytes: Callable[[str, str, bytes], None] | None = None,
                record_event: Callable[[str, str, dict], None] | None = None,
                record_peer: Callable[[str, str, str, dict], None] | None = None,
                factories: dict[str, Callable[[dict, DeviceContext], Any]] | None = None, clock: Clock | None = None) -> Stand:
    """Build every device (peers on demand, so a sensor can look at its stage whatever the file order).

    ``record_bytes(device, direction, data)``, ``record_event(device, kind, fields)`` and
    ``record_peer(device, by, op, fields)`` (a stage read that device ``by`` made through ``ctx.peer``,
    :mod:`metrostand.peers`) go to the run log; ``factories`` overrides device factories by device
    name (replay devices); ``clock`` the stand's
    clock (default: simulated for an all-simulated stand, else wall time; a replay passes a simulated one).
    """
    clock = clock or (SimClock() if spec.simulated else WallClock())
    devices: dict[str, Any] = {}
    contexts: list[DeviceContext] = []
    building: list[str] = []

    def peer(name: str, by: str) -> PeerView:
        return PeerView(build(name), by, (lambda op, f: record_peer(name, by, op, f)) if record_peer else (lambda op, f: None))

    def build(name: str) -> Any:
        if name in devices:
            return devices[name]
        if name not in spec.devices:
            raise LookupError(f"stand {spec.name!r} has no device {name!r}")
        if name in building:
            raise ValidationFailed([spec.marks.issue(("devices", name), f"devices refer to each other in a cycle: {' -> '.join(building + [name])}")])
        building.append(name)
        dev = spec.devices[name]
        ctx = DeviceContext(
            name=name, clock=clock, stand=spec.data, base_dir=spec.path.parent,
            record_bytes=(lambda d, b, n=name: record_bytes(n, d, b)) if record_bytes else (lambda d, b: None),
            record_event=(lambda k, f, n=name: record_event(n, k, f)) if record_event else (lambda k, f: None),
            peer=lambda other, by=name: peer(other, by), seed=seed, connection=dev.get("connection"),
        )
        contexts.append(ctx)
        factory = (factories or {}).get(name) or spec.kinds[name].factory
        where = spec.plugin_of(name, "its factory")
        with plugin_code(where, NOTHING_MOVED):
            device = factory(dict(dev.get("settings", {})), ctx)
        devices[name] = device
        missing = missing_members(device, spec.role(name))
        if missing:
            raise PluginBug(where, f"returned {'None' if device is None else type(device).__name__}, which lacks "
                                   f"{', '.join(missing)} of a {spec.role(name)} (metrostand.devices)", NOTHING_MOVED)
        building.pop()
        return devices[name]

    try:
        for name in spec.devices:
            build(name)
        check_safety_rates(spec, {n: getattr(d, "limits", None) or {} for n, d in devices.items()})
    except BaseException:
        Stand(spec, clock, devices, seed, contexts).close()
        raise
    ordered = {n: devices[n] for n in spec.devices}
    return Stand(spec, clock, ordered, seed, contexts)


NOTHING_MOVED = "while the stand was built: nothing moved"
ROLE_PROTOCOLS = {"stage": RotaryStage, "light": LightSource, "sensor": Sensor}


def missing_members(device: Any, role: str) -> list[str]:
    """The members of its role's protocol (:mod:`metrostand.devices`; any device: ``identify``) ``device`` lacks."""
    protocol = ROLE_PROTOCOLS.get(role, Device)
    members = {n for cls in protocol.__mro__ if Device in cls.__mro__ for n in (*vars(cls), *getattr(cls, "__annotations__", {}))
               if not n.startswith("_")} - {"close"}  # close is optional
    return sorted(m for m in members if not hasattr(device, m))


@contextmanager
def plugin_code(where: str, before: str = "", expected: tuple[type[Exception], ...] = ()) -> Iterator[None]:
    """Run plugin code: an exception that is neither expected (a UserError, a device's error, an OS error on a file or
    a connection, one of ``expected``) nor an interruption is a :class:`PluginBug` naming ``where`` (``before``:
    see there)."""
    try:
        yield
    except (UserError, DeviceError, OSError, PluginBug, *expected):
        raise
    except Exception as exc:
        raise PluginBug.raised(where, exc, before) from exc


def declared_limits(spec: StandSpec, stage: str) -> dict[str, AxisLimits]:
    """A stage's own limits as its settings declare them, for checks before it is built (``validate``, the dry run
    of a hardware stand): its device kind's ``limits`` (the same function its factory uses), else the settings'
    ``limits`` block (the hardware turntables')."""
    settings = spec.devices[stage].get("settings") or {}
    kind = spec.kinds.get(stage)
    if kind is not None and kind.limits is not None:
        return kind.limits(settings)
    given = settings.get("limits")
    known = {f.name for f in fields(AxisLimits)}
    return {a: AxisLimits(**{k: v for k, v in lim.items() if k in known})
            for a, lim in (given.items() if isinstance(given, dict) else ()) if isinstance(lim, dict)}


def check_safety_rates(spec: StandSpec, own_limits: dict[str, Mapping[str, AxisLimits]]) -> None:
    """Reject a stage whose own rate or acceleration limit (``own_limits``: stage -> axis -> limits) exceeds the
    stand's safety block.

    Position limits are enforced on every target before anything moves (the plan check); a rate and the
    acceleration of every ramp (moves and rate segments) are the device's own settings, so a stage configured
    faster than the stand allows is refused here, before the run, rather than silently driven at its own rate.
    """
    issues = []
    for name, own in own_limits.items():
        for axis, lim in spec.safety_limits(name).items():
            if axis not in own:
                continue
            for key, unit in (("max_rate_deg_s", "deg/s"), ("max_accel_deg_s2", "deg/s²")):
                allowed, configured = lim.get(key), getattr(own[axis], key)
                if allowed is not None and not configured <= allowed:  # also a NaN limit
                    issues.append(spec.marks.issue(
                        ("safety", name, axis, key),
                        f"stage {name!r} axis {axis} is configured for {configured:g} {unit}, above this safety "
                        f"limit of {allowed:g} {unit}: lower the device's own setting"))
    if issues:
        raise ValidationFailed(issues)
