"""Loads plugins from the ``metrostand`` entry-point group and indexes what they provide.

A plugin that fails to import is kept as a :class:`PluginFailure` (entry-point name, distribution,
exception) and reported; it is never silently dropped.
"""
from __future__ import annotations

import importlib.metadata as md
import traceback
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import pluggy

from . import hooks
from .errors import UserError
from .hooks import (Analysis, Command, DataHandler, DeviceKind, Emulator, MessageCommand, ModelExtension, NominalSection,
                    ReplayFactory, RunOption, StepType)


class PluginError(UserError, LookupError):
    """A plugin or something a plugin should provide is missing or broken (an unknown name, mostly)."""


@dataclass
class PluginInfo:
    name: str  # entry-point name
    module: str
    distribution: str
    version: str
    provides: dict[str, list[str]] = field(default_factory=dict)

    def __str__(self) -> str:
        return f"plugin {self.name} ({self.distribution} {self.version})".replace(" )", ")")


@dataclass
class PluginFailure:
    name: str
    module: str
    distribution: str
    error: str
    traceback: str


_HOOKS = {
    "device_kinds": "metrostand_device_kinds",
    "step_types": "metrostand_step_types",
    "analyses": "metrostand_analyses",
    "model_extensions": "metrostand_model_extensions",
    "commands": "metrostand_commands",
    "emulators": "metrostand_emulators",
    "data_handlers": "metrostand_data_handlers",
    "live_renderers": "metrostand_live_renderers",
    "message_commands": "metrostand_message_commands",
    "replay_factories": "metrostand_replay_factories",
    "run_options": "metrostand_run_options",
    "uncertainty_models": "metrostand_uncertainty_models",
}


def _item_key(category: str, item: Any) -> str:
    if category == "device_kinds":
        return f"{item.kind}/{item.name}"
    if category == "data_handlers":
        return f"{item.command}/{item.format}"
    if category == "replay_factories":
        return item.key
    if category == "uncertainty_models":
        return item.format
    return getattr(item, "name", None) or getattr(item, "id")


class Registry:
    """Everything the installed plugins provide, by category and key."""

    def __init__(self, extra_plugins: list[Any] | None = None, entry_points: list[md.EntryPoint] | None = None,
                 builtins: bool = True):
        self.pm = pluggy.PluginManager(hooks.PROJECT)
        self.pm.add_hookspecs(hooks.Specs)
        self.plugins: list[PluginInfo] = []
        self.failures: list[PluginFailure] = []
        self._index: dict[str, dict[str, Any]] = {c: {} for c in _HOOKS}
        self._owner: dict[tuple[str, str], list[PluginInfo]] = {}  # (category, key) -> the plugins providing it
        self._broken: dict[tuple[str, str], PluginFailure] = {}  # what a plugin that failed provides
        self._checked: set[tuple[str, str]] = set()  # the parts :meth:`verify` has checked
        if builtins:  # core's own step types and replay devices, registered like any plugin
            from . import steps

            self._register(steps, PluginInfo("core", steps.__name__, "metrostand", _version()))
        eps = entry_points if entry_points is not None else list(md.entry_points(group=hooks.PROJECT))
        for ep in sorted(eps, key=lambda e: e.name):
            self._load(ep)
        for mod in extra_plugins or []:
            self._register(mod, PluginInfo(getattr(mod, "__name__", repr(mod)), getattr(mod, "__name__", ""), "(in-process)", ""))

    def _load(self, ep: md.EntryPoint) -> None:
        dist = ep.dist.name if ep.dist else "?"
        taken = next((p for p in [*self.plugins, *self.failures] if p.name == ep.name), None)
        if taken is not None:  # pluggy would refuse it with a dict of modules
            version = f" {ep.dist.version}" if ep.dist else ""
            self.failures.append(PluginFailure(ep.name, ep.value, dist, f"its entry point name {ep.name!r} (distribution "
                                               f"{dist}{version}) is taken by {taken.module} of distribution {taken.distribution}: "
                                               "one of the two must rename its entry point or be uninstalled", ""))
            return
        try:
            module = ep.load()
        except BaseException as exc:  # noqa: BLE001 - a plugin must never take the host down
            if isinstance(exc, (KeyboardInterrupt, SystemExit)):
                raise
            self.failures.append(PluginFailure(ep.name, ep.value, dist, f"{type(exc).__name__}: {exc}", traceback.format_exc()))
            return
        self._register(module, PluginInfo(ep.name, ep.value, dist, ep.dist.version if ep.dist else ""))

    def _register(self, module: Any, info: PluginInfo) -> None:
        """Index what ``module`` provides. A plugin whose hooks raise is a :class:`PluginFailure`; one found broken
        later (:meth:`verify`) too, and each part it provides is then refused by name when used. A key two plugins
        provide is refused when used, naming both (:attr:`clashes`), never one of them silently."""
        items: list[tuple[str, str, Any]] = []
        try:
            self.pm.register(module, name=info.name)
            for category, hook in _HOOKS.items():
                impl = getattr(module, hook, None)
                items += [(category, _item_key(category, item), item) for item in (impl() if impl is not None else None) or []]
        except Exception as exc:  # noqa: BLE001
            self.failures.append(PluginFailure(info.name, info.module, info.distribution, f"{type(exc).__name__}: {exc}",
                                               traceback.format_exc()))
            return
        for category, key, item in items:
            others = self._owner.setdefault((category, key), [])
            others.append(info)
            if len(others) > 1:
                self._index[category].pop(key, None)
            else:
                self._index[category][key] = item
            info.provides.setdefault(category, []).append(key)
        self.plugins.append(info)

    def verify(self) -> None:
        """Check what a part needs that loading does not check (it would cost every command, ``--help`` too, the
        import of jsonschema): each device kind's settings schema (:func:`_broken_part`). A plugin with a broken part
        becomes a :attr:`failures` entry naming it; using any part of it is then refused. A look-up verifies its part."""
        for key, item in list(self._index["device_kinds"].items()):
            self._verified("device_kinds", key, item)

    def _verified(self, category: str, key: str, item: Any) -> Any:
        if (category, key) in self._checked:
            return item
        problem = _broken_part(category, key, item)
        self._checked.add((category, key))
        if not problem:
            return item
        (info,) = self._owner[(category, key)]
        fail = PluginFailure(info.name, info.module, info.distribution, problem, "")
        self.plugins.remove(info)
        self.failures.append(fail)
        for cat, keys in info.provides.items():
            for k in keys:
                self._index[cat].pop(k, None)
                self._broken[(cat, k)] = fail
        return None

    @property
    def clashes(self) -> dict[tuple[str, str], list[PluginInfo]]:
        """The keys (category, key) several plugins provide, with those plugins: none of them is used."""
        return {k: v for k, v in self._owner.items() if len(v) > 1}

    def provider(self, category: str, key: str) -> str:
        """Who provides ``key``: ``plugin NAME (DISTRIBUTION VERSION)``."""
        return " and ".join(map(str, self._owner.get((category, key), []))) or "no plugin"

    # -- look-ups -------------------------------------------------------------------------------
    def _get(self, category: str, key: str, what: str) -> Any:
        item = self._index[category].get(key)
        if item is not None and self._verified(category, key, item) is not None:
            return item
        look = "see `metrostand plugins`"
        owners = self._owner.get((category, key), [])
        if len(owners) > 1:
            raise PluginError(f"{what} {key!r} is provided by {self.provider(category, key)}: metrostand uses neither",
                              hint=f"uninstall one of them ({look})")
        fail = self._broken.get((category, key))
        if fail is not None:
            raise PluginError(f"{what} {key!r} comes from plugin {fail.name} ({fail.distribution}), which is broken: {fail.error}",
                              hint=f"fix or uninstall that plugin ({look})")
        known = ", ".join(sorted(self._index[category])) or "none"
        failed = f"; plugins that failed to load: {', '.join(f.name for f in self.failures)}" if self.failures else ""
        raise PluginError(f"unknown {what} {key!r} (known: {known}){failed}", hint=look)

    def device_kind(self, kind: str, name: str) -> DeviceKind:
        return self._get("device_kinds", f"{kind}/{name}", "device plugin")

    def step_type(self, name: str) -> StepType:
        return self._get("step_types", name, "step type")

    def analysis(self, name: str) -> Analysis:
        return self._get("analyses", name, "analysis")

    def model_extension(self, effect_id: str) -> ModelExtension:
        return self._get("model_extensions", effect_id, "model extension")

    def command(self, name: str) -> Command:
        return self._get("commands", name, "command")

    def emulator(self, name: str) -> Emulator:
        return self._get("emulators", name, "emulator")

    def replay_factory(self, device_kind: str, role: str) -> ReplayFactory:
        """The replay factory of ``<kind>/<plugin>``, else the one of its role."""
        found = self._index["replay_factories"].get(device_kind) or self._index["replay_factories"].get(f"role:{role}")
        if found is None:
            raise PluginError(f"no replay device for {device_kind} (role {role}): its plugin provides none "
                              f"(metrostand_replay_factories) and no plugin provides one for the role")
        return found

    def nominal_sections(self) -> dict[str, NominalSection]:
        """The stand nominal sections the analyses read, by key."""
        return {a.nominal.key: a.nominal for a in self._index["analyses"].values() if a.nominal is not None}

    def all(self, category: str) -> dict[str, Any]:
        return dict(self._index[category])


def _broken_part(category: str, key: str, item: Any) -> str:
    """What is wrong with a part a plugin provides, "" when nothing: a device kind's settings schema must be a JSON
    schema (jsonschema's ``check_schema``), or a stand naming it fails with the validator's error, naming neither."""
    if category != "device_kinds":
        return ""
    import jsonschema

    try:
        jsonschema.Draft202012Validator.check_schema(item.settings_schema)
    except jsonschema.SchemaError as exc:
        where = "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in exc.path)
        return f"device kind {key}: its settings schema is no JSON schema (at schema{where}: {exc.message.splitlines()[0]})"
    return ""


def _version() -> str:
    from . import __version__

    return __version__


@lru_cache(maxsize=1)
def default_registry() -> Registry:
    """The registry of the installed plugins (loaded once per process)."""
    return Registry()


__all__ = ["Registry", "PluginError", "PluginInfo", "PluginFailure", "default_registry",
           "DeviceKind", "StepType", "Analysis", "ModelExtension", "Command", "Emulator", "MessageCommand", "NominalSection",
           "ReplayFactory", "DataHandler", "RunOption"]
