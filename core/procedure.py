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
    follows: str = ""  # ROLE.SETTING: the setting of the stand's device of that role, when the stand gives it

    def check(self, value: Any) -> Any:
        """The value, converted to the parameter's type; ``ValueError`` says what was expected."""
        want = _TYPES[self.type]
        ok = isinstance(value, want) and not (self.type in ("int", "float") and isinstance(value, bool))
        if not ok:
            raise ValueError(f"expected {self.type}, got {type(value).__name__} {value!r}")
        if self.type == "float":
            value = float(value)
        bad = [v for v in (value if isinstance(value, list) else [value]) if isinstance(v, float) and not math.isfinite(v)]
        if bad:
            raise ValueError(f"expected a finite number, got {bad[0]!r}")
        if self.min is not None and value < self.min or self.max is not None and value > self.max:
            bound = (f"in [{self.min:g}, {self.max:g}]" if self.min is not None and self.max is not None
                     else f">= {self.min:g}" if self.min is not None else f"<= {self.max:g}")
            raise ValueError(f"expected a value {bound}, got {value!r}")
        return value

    def parse(self, text: str) -> Any:
        """Convert a ``--set`` value (YAML scalar or flow list syntax) and check it."""
        value = text if self.type == "str" else yaml.load(text, Loader=Loader)
        if self.type == "float" and isinstance(value, str):
            try:  # YAML 1.1 reads 1e3 (no dot) as a string; a float parameter takes it as the number
                value = float(value)
            except ValueError:
                pass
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
    limits: dict[str, Any] = field(default_factory=dict)  # measurement name -> metrostand.limits.Limit

    @property
    def name(self) -> str:
        return self.data["name"]

    @property
    def steps(self) -> list[dict[str, Any]]:
        return self.data["steps"]

    def resolve(self, overrides: list[str] | dict[str, Any] | None = None, stand: Any = None) -> dict[str, Any]:
        """Parameter values: defaults, then ``NAME=VALUE`` overrides (strings) or a dict of typed values; with the
        ``stand`` (a :class:`~metrostand.stand.StandSpec`), a parameter that ``follows`` a device setting the stand
        gives takes that setting, and an override that differs from it is refused (the procedure would record
        another length than it says: frames = seconds x a rate that is not the device's)."""
        values = {n: p.default for n, p in self.parameters.items()}
        items = overrides.items() if isinstance(overrides, dict) else [_split_set(s) for s in overrides or []]
        items = list(items)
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
        given = {name for name, _ in items}
        for p in self.parameters.values():
            found = _stand_setting(stand, p.follows) if stand is not None and p.follows else None
            if found is None:
                continue
            where, setting = found
            if p.name in given and p.name in values and values[p.name] != setting:
                issues.append(Issue(str(self.path), *self.marks.at(("parameters", p.name)), f"--set {p.name}",
                                    f"{values[p.name]!r} differs from the stand's {where}: {setting!r} — leave --set "
                                    f"{p.name} out (it follows the stand) or change the device's setting"))
                continue
            try:
                values[p.name] = p.check(setting)
            except ValueError as exc:
                issues.append(Issue(str(stand.path), *stand.marks.at(tuple(where.split("."))), where, str(exc)))
        if issues:
            raise ValidationFailed(issues)
        return values


def _stand_setting(stand: Any, follows: str) -> tuple[str, Any] | None:
    """``(devices.DEV.settings.KEY, value)`` of ``follows`` = ``ROLE.KEY`` on the stand's only device of that role;
    ``None`` when the stand has no such device or does not give the setting (the device's own default applies)."""
    role, _, key = follows.partition(".")
    names = stand.names_of(role)
    settings = (stand.devices[names[0]].get("settings") or {}) if len(names) == 1 else {}
    return (f"devices.{names[0]}.settings.{key}", settings[key]) if key in settings else None


def _split_set(item: str) -> tuple[str, str]:
    name, sep, value = item.partition("=")
    if not sep:
        raise ValidationFailed([Issue("--set", 0, 0, item, "expected NAME=VALUE")])
    return name.strip(), value


def load_procedure(path: str | Path, registry: Any, text: str | None = None, base_dir: str | Path | None = None) -> Procedure:
    """Load and validate a procedure file (schema, parameter defaults, step types and their bodies, limits).

    ``base_dir``: the folder its relative file references (``datasheet``) resolve against (default: its own)."""
    from .limits import procedure_limits

    path = Path(path)
    data, marks, text = load_validated(path, "procedure.schema.json", text)
    issues: list[Issue] = []
    proc = Procedure(path, text, data, marks)
    for name, spec in (data.get("parameters") or {}).items():
        p = Parameter(name, spec["type"], spec["default"], spec.get("description", ""), spec.get("min"), spec.get("max"),
                      spec.get("follows", ""))
        try:
            p.default = p.check(p.default)
        except ValueError as exc:
            issues.append(marks.issue(("parameters", name, "default"), str(exc)))
        proc.parameters[name] = p
    issues += step_issues(data["steps"], ("steps",), registry, marks)
    issues += expression_issues(data["steps"], ("steps",), marks)
    if not issues:
        proc.limits, found = procedure_limits(data, marks, Path(base_dir) if base_dir else path.parent, registry)
        issues += found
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
        issues += [marks.issue(path + sub, text) for sub, text in (st.check(body, registry) if st.check else [])]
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


# Bounds on an expression's work: with them ``${9**9**9}`` or ``${[0]*10**10}`` is a clear error at once,
# not an endless computation. No angle, time or count of a procedure comes near these magnitudes.
MAX_EXPR_CHARS = 500
MAX_EXPR_OPS = 1000  # nodes evaluated per expression
MAX_MAGNITUDE = 1e15  # |number| of any intermediate result (well inside float's exact integers, 2^53)
MAX_EXPONENT = 64  # |exponent| of **
MAX_ITEMS = 100_000  # length of any list or string an expression builds


def _bounded(v: Any, expr: str) -> Any:
    """``v`` if within the bounds above (numbers finite and at most MAX_MAGNITUDE, sequences at most MAX_ITEMS)."""
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        if not math.isfinite(v) or abs(v) > MAX_MAGNITUDE:
            raise ValueError(f"${{{expr}}}: value {float(v):.3g} beyond the expression bounds (|x| <= {MAX_MAGNITUDE:g})")
    elif isinstance(v, (str, list, tuple)) and len(v) > MAX_ITEMS:
        raise ValueError(f"${{{expr}}}: a sequence of {len(v)} items, more than {MAX_ITEMS}")
    return v


def _binop(op: type, a: Any, b: Any, expr: str) -> Any:
    """``a op b`` with its cost bounded before it is computed (powers, repeated sequences)."""
    if op is ast.Pow and isinstance(b, (int, float)) and not isinstance(b, bool) and abs(b) > MAX_EXPONENT:
        raise ValueError(f"${{{expr}}}: exponent {b:.3g} beyond the expression bounds (|exponent| <= {MAX_EXPONENT})")
    if op is ast.Mult:
        for seq, n in ((a, b), (b, a)):
            if isinstance(seq, (str, list, tuple)) and isinstance(n, int) and len(seq) * n > MAX_ITEMS:
                raise ValueError(f"${{{expr}}}: a sequence of {len(seq) * n} items, more than {MAX_ITEMS}")
    try:
        return _BINOPS[op](a, b)
    except OverflowError:
        raise ValueError(f"${{{expr}}}: result beyond the expression bounds (|x| <= {MAX_MAGNITUDE:g})") from None


def evaluate(expr: str, names: dict[str, Any]) -> Any:
    """Evaluate a small arithmetic expression over ``names`` (numbers, + - * / // % **, [i], abs/min/max/...).

    Its work is bounded (``MAX_EXPR_*``, ``MAX_MAGNITUDE``, ``MAX_EXPONENT``, ``MAX_ITEMS``): beyond them a
    ``ValueError`` names the bound.
    """
    ops = 0

    def ev(n: ast.AST) -> Any:
        nonlocal ops
        ops += 1
        if ops > MAX_EXPR_OPS:
            raise ValueError(f"${{{expr}}}: more than {MAX_EXPR_OPS} operations")
        return _bounded(node(n), expr)

    def node(n: ast.AST) -> Any:
        if isinstance(n, ast.Expression):
            return ev(n.body)
        if isinstance(n, ast.Constant):
            return n.value
        if isinstance(n, ast.Name):
            if n.id in names:
                return names[n.id]
            raise ValueError(f"unknown name {n.id!r} in ${{{expr}}} (known: {', '.join(sorted(names))})")
        if isinstance(n, ast.BinOp) and type(n.op) in _BINOPS:
            return _binop(type(n.op), ev(n.left), ev(n.right), expr)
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

    if len(expr) > MAX_EXPR_CHARS:
        raise ValueError(f"expression of {len(expr)} characters, more than {MAX_EXPR_CHARS}")
    try:
        tree = ast.parse(expr.strip(), mode="eval")
    except (SyntaxError, RecursionError, MemoryError):
        raise ValueError(f"bad expression ${{{expr}}}") from None
    return ev(tree)


def expression_issues(value: Any, path: tuple, marks: Marks) -> list[Issue]:
    """Expressions that cannot be evaluated whatever the parameters: bad syntax, or constant and out of bounds."""
    if isinstance(value, list):
        return [i for k, v in enumerate(value) for i in expression_issues(v, path + (k,), marks)]
    if isinstance(value, dict):
        return [i for k, v in value.items() for i in expression_issues(v, path + (k,), marks)]
    issues = []
    for expr in _EXPR.findall(value) if isinstance(value, str) else []:
        try:
            tree = ast.parse(expr.strip(), mode="eval") if len(expr) <= MAX_EXPR_CHARS else None
            if tree is None or not any(isinstance(n, ast.Name) and n.id not in _FUNCS for n in ast.walk(tree)):
                evaluate(expr, {})
        except (SyntaxError, RecursionError, MemoryError):
            issues.append(marks.issue(path, f"bad expression ${{{expr}}}"))
        except (ValueError, TypeError, ZeroDivisionError, IndexError, KeyError) as exc:
            issues.append(marks.issue(path, str(exc)))
    return issues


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
        except (ValueError, TypeError, KeyError, IndexError, ZeroDivisionError, OverflowError) as exc:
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
