"""The test plugin packages in tests/ (vendor_plugin, inclinometer_plugin): their entry points, installed or not."""
from __future__ import annotations

import importlib.metadata as md
import sys
from pathlib import Path

HERE = Path(__file__).parent


def entry_point(name: str, module: str, folder: str) -> md.EntryPoint:
    """The installed entry point ``name``, else one loading ``module`` from ``tests/<folder>`` (as pip would install it)."""
    try:
        return next(ep for ep in md.entry_points(group="metrostand") if ep.name == name)
    except StopIteration:
        sys.path.insert(0, str(HERE / folder))
        return md.EntryPoint(name, module, "metrostand")
