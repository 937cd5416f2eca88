"""The effects catalogue of docs/conventions.md §8 as model extensions, one module per effect.

Each effect module defines ``EXTENSION`` (a :class:`metrostand.hooks.ModelExtension` whose factory
builds the :class:`model.Effect` from its settings); this package finds them by listing its own
modules, so adding an effect means adding one module and touching no other.
"""
from __future__ import annotations

import importlib
import pkgutil

from metrostand.hooks import ModelExtension, hookimpl

_NOT_EFFECTS = {"common"}


def extensions() -> list[ModelExtension]:
    """The catalogue's extensions, in module-name order."""
    out = []
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
        if info.name not in _NOT_EFFECTS and not info.name.startswith("_"):
            out.append(importlib.import_module(f"{__name__}.{info.name}").EXTENSION)
    return out


@hookimpl
def metrostand_model_extensions() -> list[ModelExtension]:
    return extensions()
