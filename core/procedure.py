"""Procedure files: typed parameters, ``${expression}`` substitution and compilation to :class:`Msg` streams.

A procedure is ``{name, description, parameters: {NAME: {type, default, ...}}, steps: [...]}``; each
step is a one-key mapping ``{<step type>: <body>}``. Step types come from the ``metrostand_step_types``
hook (core's built-ins live in :mod:`metrostand.steps`); a step type's ``schema`` validates its body,
and any body property whose schema carries ``"x-steps": true`` holds nested steps.
"""
from __future__ import annotations

import ast
import json
import math
import operator
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator

import yaml

from .messages import Msg
from .validation import Issue, Loader, Marks, ValidationFailed, dotted, load_validated, schema_issues

_TYPES: dict[str, type | tuple] = {"int": int, "float": (int, float), "bool": bool, "str": str, "list": list}


@dataclass
class Parameter:
    name: str
    type: str
    default: Any
    description: str = ""
    min: float | None = None
    max: float | None = None

    def check(self, value: Any) -> Any:
        """The value, converted to the parameter's type; ``ValueError`` says what was expected."""
        want = _TYPES[self.type]
        ok = isinstance(value, want) and not (self.type in ("int", "float") and isinstance(value, bool))
        if not ok:
            raise ValueError(f"expected {self.type}, got {type(value).__name__} {value!r}")
        if self.type == "float":
            value = float(value)
        if self.min is not None and value < self.min or self.max is not None and value > self.max:
            raise ValueError(f"expected a value in [{self.min}, {self.max}], got {value!r}")
        return value

    def parse(self, text: str) -> Any:
        """Convert a ``--set`` value (YAML scalar or flow list syntax) and check it."""
        value = text if self.type == "str" else yaml.load(text, Loader=Loader)
        if self.type == "float" and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        return self.check(value)


@dataclass
class Procedure:
    path: Path
    text: str
    data: dict[str, Any]
    marks: Marks
    parameters: dict[str, Parameter] = field(default_factory=dict)

    @property
    def name(self) -> str:
        return self.data["name"]

    @property
    def steps(self) -> list[dict[str, Any]]:
        return self.data["steps"]

    def resolve(self, overrides: list[str] | dict[str, Any] | None = None) -> dict[str, Any]:
        """Parameter values: defaults, then ``NAME=VALUE`` overrides (strings) or a dict of typed values."""
        values = {n: p.default for n, p in self.parameters.items()}
        items = overrides.items() if isinstance(overrides, dict) else [_split_set(s) for s in overrides or []]
        issues = []
        for name, raw in items:
            p = self.parameters.get(name)
            where = self.marks.at(("parameters",), key=True)
            if p is None:
                known = ", ".join(sorted(self.parameters)) or "none"
                issues.append(Issue(str(self.path), *where, f"--set {name}", f"unknown parameter (known: {known})"))
                continue
            try:
                values[name] = p.parse(raw) if isinstance(raw, str) and not isinstance(overrides, dict) else p.check(raw)
            except (ValueError, yaml.YAMLError) as exc:
                issues.append(Issue(str(self.path), *self.marks.at(("parameters", name)), f"--set {name}", str(exc)))
        if issues:
            raise ValidationFailed(issues)
        return values


def _split_set(item: str) -> tuple[str, str]:
    name, sep, value = item.partition("=")
    if not sep:
        raise ValidationFailed([Issue("--set", 0, 0, item, "expected NAME=VALUE")])
    return name.strip(), value


def load_procedure(path: str | Path, registry: Any, text: str | None = None) -> Procedure:
    """Load and validate a procedure file (schema, parameter defaults, step types and their bodies)."""
    path = Path(path)
    data, marks, text = load_validated(path, "procedure.schema.json", text)
    issues: list[Issue] = []
    proc = Procedure(path, text, data, marks)
    for name, spec in (data.get("parameters") or {}).items():
        p = Parameter(name, spec["type"], spec["default"], spec.get("description", ""), spec.get("min"), spec.get("max"))
        try:
            p.default = p.check(p.default)
        except ValueError as exc:
            issues.append(marks.issue(("parameters", name, "default"), str(exc)))
        proc.parameters[name] = p
    issues += step_issues(data["steps"], ("steps",), registry, marks)
    if issues:
        raise ValidationFailed(issues)
    return proc


def step_issues(steps: list[Any], base: tuple, registry: Any, marks: Marks) -> list[Issue]:
    """Unknown step types and step bodies that fail their type's schema, nested steps included."""
    from .registry import PluginError

    issues: list[Issue] = []
    for i, step in enumerate(steps):
        (kind, body), = step.items()
        path = base + (i, kind)
        try:
            st = registry.step_type(kind)
        except PluginError as exc:
            issues.append(marks.issue(path, str(exc), key=True))
            continue
        body = {} if body is None else body
        found = schema_issues(body, st.schema, marks, path)
        issues += found
        if found or not isinstance(body, dict):
            continue
        for key, sub in st.schema.get("properties", {}).items():
            if sub.get("x-steps") and isinstance(body.get(key), list):
                issues += step_issues(body[key], path + (key,), registry, marks)
    return issues


# -- expressions ---------------------------------------------------------------------------------

_EXPR = re.compile(r"\$\{([^}]*)\}")
_BINOPS = {ast.Add: operator.add, ast.Sub: operator.sub, ast.Mult: operator.mul, ast.Div: operator.truediv,
           ast.FloorDiv: operator.floordiv, ast.Mod: operator.mod, ast.Pow: operator.pow}
_FUNCS = {"abs": abs, "min": min, "max": max, "round": round, "len": len, "int": int, "float": float,
          "sqrt": math.sqrt}


def evaluate(expr: str, names: dict[str, Any]) -> Any:
    """Evaluate a small arithmetic expression over ``names`` (numbers, + - * / // % **, [i], abs/min/max/...)."""
    def ev(n: ast.AST) -> Any:
        if isinstance(n, ast.Expression):
            return ev(n.body)
        if isinstance(n, ast.Constant):
            return n.value
        if isinstance(n, ast.Name):
            if n.id in names:
                return names[n.id]
            raise ValueError(f"unknown name {n.id!r} in ${{{expr}}} (known: {', '.join(sorted(names))})")
        if isinstance(n, ast.BinOp) and type(n.op) in _BINOPS:
            return _BINOPS[type(n.op)](ev(n.left), ev(n.right))
        if isinstance(n, ast.UnaryOp) and isinstance(n.op, (ast.USub, ast.UAdd)):
            v = ev(n.operand)
            return -v if isinstance(n.op, ast.USub) else v
        if isinstance(n, ast.Subscript):
            return ev(n.value)[ev(n.slice)]
        if isinstance(n, (ast.List, ast.Tuple)):
            return [ev(e) for e in n.elts]
        if isinstance(n, ast.Call) and isinstance(n.func, ast.Name) and n.func.id in _FUNCS and not n.keywords:
            return _FUNCS[n.func.id](*[ev(a) for a in n.args])
        raise ValueError(f"unsupported expression ${{{expr}}}")

    try:
        tree = ast.parse(expr.strip(), mode="eval")
    except SyntaxError:
        raise ValueError(f"bad expression ${{{expr}}}") from None
    return ev(tree)


def substitute(value: Any, names: dict[str, Any]) -> Any:
    """Replace ``${...}`` in strings (recursively in lists and dicts); a whole-string expression keeps its type."""
    if isinstance(value, str) and "${" in value:
        m = _EXPR.fullmatch(value.strip())
        if m:
            return evaluate(m.group(1), names)
        return _EXPR.sub(lambda mm: str(evaluate(mm.group(1), names)), value)
    if isinstance(value, list):
        return [substitute(v, names) for v in value]
    if isinstance(value, dict):
        return {k: substitute(v, names) for k, v in value.items()}
    return value


# -- compilation ---------------------------------------------------------------------------------

class CompileError(ValueError):
    def __init__(self, path: tuple, message: str):
        super().__init__(message)
        self.path = path


@dataclass
class CompileContext:
    """State of a compilation: what step types' ``compile(body, ctx)`` may use.

    ``stand`` is the stand's spec (:class:`metrostand.stand.StandSpec`), ``params`` the resolved
    parameters, ``names`` parameters plus loop variables, ``tags`` the tags subsequent points get (steps
    of plugins set them), ``station`` the stage position {axis: deg} point patterns centre on by default.
    """

    registry: Any
    stand: Any
    params: dict[str, Any]
    marks: Marks
    names: dict[str, Any] = field(default_factory=dict)
    tags: dict[str, Any] = field(default_factory=dict)
    station: dict[str, float] = field(default_factory=dict)
    path: tuple = ()
    label: str = ""
    point: int | None = None
    seq: int = 0
    group_index: dict[str, int] = field(default_factory=dict)

    def eval(self, value: Any) -> Any:
        try:
            return substitute(value, self.names)
        except (ValueError, TypeError, KeyError, IndexError, ZeroDivisionError) as exc:
            raise CompileError(self.path, str(exc)) from None

    def error(self, message: str) -> CompileError:
        return CompileError(self.path, message)

    def msg(self, command: str, device: str | None = None, **args: Any) -> Msg:
        """A message from the step being compiled, tagged with the point in progress (if any)."""
        return Msg(command, device, args, self.label, self.point)

    def device(self, role: str, name: str | None) -> str:
        """The named device of ``role`` (stage, light, sensor), or the stand's only one."""
        try:
            return self.stand.device_of(role, name)
        except LookupError as exc:
            raise self.error(str(exc)) from None

    def new_point(self, test_every: int) -> tuple[int, dict[str, Any]]:
        """(seq, tags) of the next point: the current tags plus ``index`` (its number among the points with the
        same tags) and ``role`` (every ``test_every``-th of them ``test``, else ``cal``)."""
        seq, self.seq = self.seq, self.seq + 1
        group = json.dumps(self.tags, sort_keys=True, default=str)
        index = self.group_index.get(group, 0)
        self.group_index[group] = index + 1
        role = "test" if test_every and index % test_every == test_every - 1 else "cal"
        return seq, {**self.tags, "index": index, "role": role}

    def compile_steps(self, steps: list[dict[str, Any]], key: tuple, label: str = "") -> Iterator[Msg]:
        """Compile nested ``steps`` found at JSON path ``self.path + key`` (``label`` adds e.g. ``[n=2]``)."""
        outer_path, outer_label = self.path, self.label
        prefix = f"{outer_label}{label}." if outer_label else ""
        for i, step in enumerate(steps):
            (kind, body), = step.items()
            self.path = outer_path + key + (i, kind)
            self.label = f"{prefix}{dotted(key)}[{i}].{kind}"
            st = self.registry.step_type(kind)
            yield from st.compile({} if body is None else body, self)
        self.path, self.label = outer_path, outer_label


def compile_procedure(proc: Procedure, stand: Any, params: dict[str, Any], registry: Any) -> Iterator[Msg]:
    """The procedure's message stream; a :class:`CompileError` is re-raised as a located :class:`ValidationFailed`."""
    ctx = CompileContext(registry, stand, params, proc.marks, names=dict(params))
    try:
        yield from ctx.compile_steps(proc.steps, ("steps",))
    except CompileError as exc:
        raise ValidationFailed([proc.marks.issue(exc.path, str(exc))]) from None
