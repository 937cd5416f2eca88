"""The plugin author's documents stay true: CONTRIBUTING.md names every hook specification of ``core/hooks.py``,
and every ``metrostand.<module>.<name>`` docs/writing-a-driver.md and docs/adding-a-sensor-type.md cite exists."""
import importlib
import re
from pathlib import Path

import pytest

from metrostand.hooks import PROJECT, Specs

ROOT = Path(__file__).resolve().parents[1]


def test_contributing_names_every_hookspec():
    specs = sorted(name for name, f in vars(Specs).items() if hasattr(f, f"{PROJECT}_spec"))  # pluggy's hookspec mark
    text = (ROOT / "CONTRIBUTING.md").read_text(encoding="utf-8")
    assert "metrostand_device_kinds" in specs, specs
    assert [name for name in specs if f"`{name}`" not in text] == []


def _resolves(dotted: str) -> bool:
    parts = dotted.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        try:
            for attr in parts[i:]:
                obj = getattr(obj, attr)
        except AttributeError:
            return False
        return True
    return False


@pytest.mark.parametrize("doc", ["writing-a-driver.md", "adding-a-sensor-type.md"])
def test_cited_names_exist(doc):
    names = set(re.findall(r"\bmetrostand(?:\.[A-Za-z_]\w*)+", (ROOT / "docs" / doc).read_text(encoding="utf-8")))
    assert names, doc
    assert sorted(n for n in names if not _resolves(n.rstrip("."))) == []
