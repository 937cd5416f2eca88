"""No module of core, the plugins or the tests reaches into another module's private names (CONTRIBUTING: small
modules, public APIs): no ``from .other import _name`` and no ``obj._name`` (nor ``getattr``, ``setattr``,
``monkeypatch.setattr`` naming it) unless the module itself defines ``_name`` (its own class's attribute or
method). A test observes what the code offers publicly; helpers tests share live in public helper modules of
tests/ (``archive_support``, ``emulated_grid``)."""
from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _private(name: str) -> bool:
    return name.startswith("_") and not name.startswith("__")


def foreign_private_uses(path: Path) -> list[str]:
    """``file:line: what`` for every private name of another module that ``path`` uses."""
    tree = ast.parse(path.read_text(), str(path))
    own = {n.name for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef))}
    own |= {n.target.id for n in ast.walk(tree) if isinstance(n, ast.AnnAssign) and isinstance(n.target, ast.Name)}
    own |= {n.attr for n in ast.walk(tree) if isinstance(n, ast.Attribute) and isinstance(n.value, ast.Name)
            and n.value.id in ("self", "cls")}
    rel = path.relative_to(ROOT) if ROOT in path.parents else path.name
    out = []
    for n in ast.walk(tree):
        if isinstance(n, ast.ImportFrom):
            out += [f"{rel}:{n.lineno}: imports {a.name} from {n.module or '.'}" for a in n.names if _private(a.name)]
        elif isinstance(n, ast.Attribute) and _private(n.attr) and n.attr not in own:
            out.append(f"{rel}:{n.lineno}: uses .{n.attr} of {ast.unparse(n.value)}")
        elif (name := _named_attribute(n)) and _private(name) and name not in own:  # getattr(x, "_a"), monkeypatch's
            out.append(f"{rel}:{n.lineno}: uses .{name} of {ast.unparse(n.args[0])}")
    return out


def _named_attribute(n: ast.AST) -> str | None:
    """The attribute ``n`` names as a string: ``getattr``/``setattr``/``hasattr``/``delattr(obj, "name", ...)``, also
    as a method (``monkeypatch.setattr(obj, "name", value)``)."""
    if not (isinstance(n, ast.Call) and len(n.args) >= 2 and isinstance(n.args[1], ast.Constant)
            and isinstance(n.args[1].value, str)):
        return None
    func = n.func.id if isinstance(n.func, ast.Name) else n.func.attr if isinstance(n.func, ast.Attribute) else ""
    return n.args[1].value if func in ("getattr", "setattr", "hasattr", "delattr") else None


# (file, use) of a third party's private name: pyserial's socket:// port, whose socket closed directly skips the
# 0.3 s pause pyserial's close() makes; argparse, which has no public way to list a parser's sub-commands (the test
# that every command has a bad-input case walks them)
THIRD_PARTY = {("core/transport/serial_line.py", "uses ._socket of port"),
               ("tests/test_cli_bad_input.py", "uses ._actions of parser"),
               ("tests/test_cli_bad_input.py", "uses ._SubParsersAction of argparse")}


def test_no_module_uses_another_modules_private_names():
    found = [hit for d in ("core", "plugins", "tests") for p in sorted((ROOT / d).rglob("*.py")) for hit in foreign_private_uses(p)]
    ours = [h for h in found if (h.split(":")[0], h.split(": ", 1)[1]) not in THIRD_PARTY]
    assert ours == [], "\n".join(ours)


def test_the_check_sees_a_foreign_private_attribute(tmp_path):
    probe = tmp_path / "probe.py"
    probe.write_text("from .source import ImuSource, _noise\n\n\ndef f(s: ImuSource):\n    return s._noise\n")
    assert foreign_private_uses(probe) == ["probe.py:1: imports _noise from source", "probe.py:5: uses ._noise of s"]


def test_the_check_sees_a_private_attribute_named_by_a_string(tmp_path):
    probe = tmp_path / "probe.py"
    probe.write_text("import live\n\n\ndef test(monkeypatch):\n    monkeypatch.setattr(live, \"_register\", print)\n"
                     "    return getattr(live, \"_open\", None), getattr(live, \"open\")\n")
    assert foreign_private_uses(probe) == ["probe.py:5: uses ._register of live", "probe.py:6: uses ._open of live"]
