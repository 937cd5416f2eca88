"""No import cycle hidden inside a function: a module may import another inside a function (heavy modules load
on use, so ``metrostand --help`` answers fast), but never one that imports it back at module level, nor one it
has loaded already (such an import defers nothing and only hides what the module depends on).

Read from the source (``ast``), so the test sees every function, called or not. Module-level imports are the
graph; one inside a function is a hidden cycle when its target reaches the importing module along that graph.
Imports under ``if TYPE_CHECKING:`` run only for type checkers and are not edges.
"""
from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = {"core": "metrostand", "plugins": "metrostand.plugins"}  # the pyproject's package layout
# Looked up when called, not bound when loaded: tests give the CLI their own plugins by replacing
# metrostand.registry.default_registry, which only a name imported at the call sees.
LATE_BOUND = frozenset({"default_registry"})


def _modules() -> dict[str, Path]:
    mods: dict[str, Path] = {}
    for folder, package in PACKAGES.items():
        for path in (ROOT / folder).rglob("*.py"):
            parts = list(path.relative_to(ROOT / folder).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            mods[".".join([package, *parts])] = path
    return mods


MODULES = _modules()


def _targets(module: str, node: ast.Import | ast.ImportFrom, is_package: bool) -> list[str]:
    """The metrostand modules an import statement loads (a package's own parent is loaded already)."""
    if isinstance(node, ast.Import):
        return [a.name for a in node.names if a.name in MODULES]
    if node.level:
        base = module.split(".") if is_package else module.split(".")[:-1]
        base = base[:len(base) - node.level + 1]
        source = ".".join(base + ([node.module] if node.module else []))
    else:
        source = node.module or ""
    found = [f"{source}.{a.name}" for a in node.names if f"{source}.{a.name}" in MODULES]
    if len(found) < len(node.names) and source in MODULES:
        found.append(source)  # a name defined in the module (or package) itself
    return found


def _imports() -> tuple[dict[str, set[str]], list[tuple[str, int, str]]]:
    """Module-level edges and ``(module, line, target)`` of every import inside a function."""
    top: dict[str, set[str]] = {m: set() for m in MODULES}
    inner: list[tuple[str, int, str]] = []
    for module, path in MODULES.items():
        is_package = path.name == "__init__.py"

        def visit(node: ast.AST, in_function: bool) -> None:
            for child in ast.iter_child_nodes(node):
                if isinstance(child, (ast.Import, ast.ImportFrom)):
                    for target in _targets(module, child, is_package):
                        if in_function:
                            inner.append((module, child.lineno, target))
                        else:
                            top[module].add(target)
                elif isinstance(child, ast.If) and "TYPE_CHECKING" in ast.unparse(child.test):
                    visit(ast.Module(body=child.orelse, type_ignores=[]), in_function)
                else:
                    visit(child, in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)))

        visit(ast.parse(path.read_text(encoding="utf-8")), False)
    return top, inner


def _reaches(top: dict[str, set[str]], start: str, goal: str) -> list[str] | None:
    """The module-level import path from ``start`` to ``goal``, None when there is none."""
    paths, seen = [[start]], {start}
    while paths:
        path = paths.pop()
        if path[-1] == goal:
            return path
        for nxt in top[path[-1]] - seen:
            seen.add(nxt)
            paths.append([*path, nxt])
    return None


def test_the_graph_is_read():
    top, inner = _imports()
    assert "metrostand.errors" in top["metrostand.cli"] or any(m == "metrostand.cli" for m, _, _ in inner)
    assert "metrostand.plugins.multifov.model" in top["metrostand.plugins.multifov.estimator"]
    assert len(inner) > 100


def test_no_cycle_hidden_inside_a_function():
    top, inner = _imports()
    cycles = []
    for module, line, target in inner:
        back = _reaches(top, target, module)
        if back is not None and target != module:
            cycles.append(f"{MODULES[module].relative_to(ROOT)}:{line}: imports {target}, which imports it back "
                          f"({' -> '.join(back)})")
    assert not cycles, "\n".join(cycles)


def _loaded(top: dict[str, set[str]], module: str) -> set[str]:
    """Every module that loading ``module`` loads (its module-level imports, theirs, and so on)."""
    seen, todo = set(top[module]), list(top[module])
    while todo:
        for nxt in top[todo.pop()] - seen:
            seen.add(nxt)
            todo.append(nxt)
    return seen


def _late_bound(module: str, line: int) -> bool:
    """Whether the import at ``line`` of ``module`` takes :data:`LATE_BOUND` names only."""
    node = next(n for n in ast.walk(ast.parse(MODULES[module].read_text(encoding="utf-8")))
                if isinstance(n, (ast.Import, ast.ImportFrom)) and n.lineno == line)
    return all(a.name in LATE_BOUND for a in node.names)


def test_an_import_inside_a_function_defers_loading():
    top, inner = _imports()
    loaded = {m: _loaded(top, m) for m in {m for m, _, _ in inner}}
    needless = [f"{MODULES[m].relative_to(ROOT)}:{line}: imports {target}, which the module has loaded already "
                "(move the import to the top)" for m, line, target in inner
                if target in loaded[m] and not _late_bound(m, line)]
    assert not needless, "\n".join(needless)


def test_a_hidden_cycle_is_found(tmp_path, monkeypatch):
    """The check itself: two modules that import each other, one of them inside a function."""
    (tmp_path / "core").mkdir()
    (tmp_path / "plugins").mkdir()
    (tmp_path / "core" / "__init__.py").write_text("")
    (tmp_path / "core" / "a.py").write_text("from .b import B\n")
    (tmp_path / "core" / "b.py").write_text("B = 1\ndef f():\n    from .a import x\n")
    monkeypatch.setattr(__import__(__name__), "ROOT", tmp_path)
    monkeypatch.setattr(__import__(__name__), "MODULES", _modules())
    top, inner = _imports()
    assert inner == [("metrostand.b", 3, "metrostand.a")]
    assert _reaches(top, "metrostand.a", "metrostand.b") == ["metrostand.a", "metrostand.b"]
    assert _loaded(top, "metrostand.a") == {"metrostand.b"}
