"""The format of a data set, and the plugin command that handles it (``metrostand_data_handlers``).

``metrostand calibrate DATA`` and ``metrostand diagnose DATA`` find the analysis from the data: a data set's
descriptor names its format (``format: imu-dataset/1``); a plugin that registered a handler for that
command and format runs instead of the command's default analysis.
"""
from __future__ import annotations

import argparse
from pathlib import Path
from typing import Callable


def data_format(path: str | Path) -> str | None:
    """The ``format:`` of a data set descriptor (a ``.yaml`` file, or a folder holding ``dataset.yaml``);
    None for anything else (run logs, which their commands read themselves)."""
    p = Path(path)
    if p.is_dir():
        p = p / "dataset.yaml"
    if p.suffix not in (".yaml", ".yml") or not p.is_file():
        return None
    import yaml

    try:
        doc = yaml.safe_load(p.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, yaml.YAMLError):
        return None  # not readable as YAML: the command's own reader says where and why
    return doc.get("format") if isinstance(doc, dict) else None


def handler(command: str, path: str | Path) -> Callable[[argparse.Namespace], int] | None:
    """The registered handler of ``command`` for the format of the data at ``path``, if any."""
    from .registry import default_registry

    fmt = data_format(path)
    if fmt is None:
        return None
    found = default_registry().all("data_handlers").get(f"{command}/{fmt}")
    return found.run if found else None
