"""YAML loading with line/column tracking and JSON-Schema validation with located messages.

Every problem becomes an :class:`Issue` printed as ``FILE:LINE:COL: field.path: what was expected``
(lines and columns from 1). :func:`load_yaml` keeps the mark of every key and value; schema errors
are mapped back onto them.
"""
from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, Iterable

import yaml

from .errors import UserError, read_text

PathT = tuple  # a JSON path: keys and list indices


@dataclass(frozen=True)
class Issue:
    file: str
    line: int
    col: int
    path: str
    message: str

    def __str__(self) -> str:
        where = ":".join(str(x) for x in (self.file, self.line, self.col) if x)  # line/col 0: not applicable
        return f"{where}: {self.path or '(top)'}: {self.message}"


class ValidationFailed(UserError, ValueError):
    """One or more :class:`Issue` s; ``str()`` lists them one a line (the CLI prints each as its own line)."""

    def __init__(self, issues: list[Issue]):
        self.issues = issues
        first = issues[0]
        super().__init__(first.message, file=first.file, line=first.line or None, col=first.col or None)

    def __str__(self) -> str:
        return "\n".join(str(i) for i in self.issues)

    def lines(self) -> list[str]:
        return [str(i) for i in self.issues]


def dotted(path: Iterable[Any]) -> str:
    """``("steps", 2, "move", "outer")`` -> ``steps[2].move.outer``."""
    out = ""
    for p in path:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else str(p))
    return out


class Marks:
    """Line/column (1-based) of every key and value of a loaded YAML document, by JSON path."""

    def __init__(self, file: str):
        self.file = file
        self.value: dict[PathT, tuple[int, int]] = {}
        self.key: dict[PathT, tuple[int, int]] = {}

    def at(self, path: PathT, *, key: bool = False) -> tuple[int, int]:
        """Mark of ``path`` (its key if ``key`` and known), else of its nearest known parent."""
        path = tuple(path)
        while True:
            if key and path in self.key:
                return self.key[path]
            if path in self.value:
                return self.value[path]
            if not path:
                return (1, 1)
            path = path[:-1]

    def issue(self, path: PathT, message: str, *, key: bool = False) -> Issue:
        line, col = self.at(path, key=key)
        return Issue(self.file, line, col, dotted(path), message)


class Loader(yaml.SafeLoader):
    """SafeLoader with YAML 1.2 booleans: only true/false (``on``, ``off``, ``yes``, ``no`` stay strings)."""


Loader.yaml_implicit_resolvers = {
    ch: [(tag, rx) for tag, rx in rs if tag != "tag:yaml.org,2002:bool"]
    for ch, rs in yaml.SafeLoader.yaml_implicit_resolvers.items()
}
Loader.add_implicit_resolver("tag:yaml.org,2002:bool", re.compile(r"^(?:true|True|TRUE|false|False|FALSE)$"),
                             list("tTfF"))


def _mark(node: yaml.Node) -> tuple[int, int]:
    return node.start_mark.line + 1, node.start_mark.column + 1


def load_yaml_text(text: str, file: str) -> tuple[Any, Marks]:
    """Parse one YAML document; raise :class:`ValidationFailed` for syntax errors and duplicate keys."""
    marks = Marks(file)
    loader = Loader(text)
    try:
        node = loader.get_single_node()
        if node is None:
            return None, marks
        return _build(loader, node, (), marks), marks
    except yaml.MarkedYAMLError as exc:
        m = exc.problem_mark or exc.context_mark
        line, col = (m.line + 1, m.column + 1) if m else (1, 1)
        raise ValidationFailed([Issue(file, line, col, "", f"YAML syntax error: {exc.problem or exc}")]) from None
    finally:
        loader.dispose()


def load_yaml(path: str | Path) -> tuple[Any, Marks, str]:
    """Read and parse a YAML file; returns (data, marks, text)."""
    text = read_text(path, "YAML")
    data, marks = load_yaml_text(text, str(path))
    return data, marks, text


def _build(loader: Loader, node: yaml.Node, path: PathT, marks: Marks) -> Any:
    marks.value[path] = _mark(node)
    if isinstance(node, yaml.MappingNode):
        loader.flatten_mapping(node)
        out: dict[Any, Any] = {}
        for knode, vnode in node.value:
            key = loader.construct_object(knode, deep=True)
            if key in out:
                line, col = _mark(knode)
                raise ValidationFailed([Issue(marks.file, line, col, dotted(path + (key,)), "duplicate key")])
            marks.key[path + (key,)] = _mark(knode)
            out[key] = _build(loader, vnode, path + (key,), marks)
        return out
    if isinstance(node, yaml.SequenceNode):
        return [_build(loader, n, path + (i,), marks) for i, n in enumerate(node.value)]
    return loader.construct_object(node, deep=True)


# -- JSON Schema ---------------------------------------------------------------------------------

def load_schema(name: str) -> dict[str, Any]:
    """A schema of ``metrostand.schemas`` by file name (``stand.schema.json``)."""
    return json.loads(resources.files("metrostand.schemas").joinpath(name).read_text(encoding="utf-8"))


def schema_format(name: str) -> str:
    """The document format a schema of ``metrostand.schemas`` fixes (its ``properties.format.const``,
    ``metrostand-budget/1``): the one statement of a format that plugins writing and reading it share."""
    return load_schema(name)["properties"]["format"]["const"]


def _nearest(word: Any, known: Iterable[str]) -> str | None:
    """The known key ``word`` is most likely a misspelling of (difflib's ratio at least 0.6), or None."""
    import difflib

    near = difflib.get_close_matches(str(word), sorted(known), n=1)
    return near[0] if near else None


def _describe(err: Any) -> tuple[str, bool, tuple] | None:
    """(message, point-at-key?, extra path) for one jsonschema error; None for one another issue says better."""
    v, inst, sch = err.validator, err.instance, err.schema
    if isinstance(sch, dict) and "errorMessage" in sch:  # a schema's own wording (ajv-errors' keyword)
        return str(sch["errorMessage"]), False, ()
    if v == "additionalProperties" and isinstance(inst, dict):
        known = set(sch.get("properties", {}))
        extra = [k for k in inst if k not in known]
        allowed = ", ".join(sorted(known)) or "none"
        near = _nearest(extra[0], known)
        guess = f", did you mean {near!r}?" if near else ""
        return f"unknown key {extra[0]!r}{guess} (expected one of: {allowed})", True, (extra[0],)
    if v == "required":
        missing = err.message.split("'")[1] if "'" in err.message else err.message
        if isinstance(inst, dict) and any(_nearest(k, [missing]) for k in inst if k not in sch.get("properties", {})):
            return None  # a misspelt key: its "unknown key ..., did you mean" issue says it at its own line
        return f"missing required field {missing!r}", False, ()
    if v == "type":
        want = sch.get("type")
        want = " or ".join(want) if isinstance(want, list) else want
        return f"expected {want}, got {type(inst).__name__} {inst!r}", False, ()
    if v == "enum":
        return f"expected one of {', '.join(map(repr, sch['enum']))}, got {inst!r}", False, ()
    return err.message, False, ()


def in_file_order(issues: Iterable[Issue]) -> list[Issue]:
    """``issues`` without repeats, in file order (line, column, then message)."""
    return sorted(set(issues), key=lambda i: (i.line, i.col, i.message))


def schema_problems(data: Any, schema: dict[str, Any]) -> list[tuple[PathT, str, bool]]:
    """Validate ``data`` against ``schema``: (JSON path within ``data``, message, point-at-key?) of each problem."""
    import jsonschema

    validator = jsonschema.Draft202012Validator(schema)
    problems = []
    for err in validator.iter_errors(data):
        leaf = err
        if err.context:  # oneOf/anyOf: the best-matching branch's error, one of a branch of the value's type if any
            typed = [e for e in err.context if e.validator != "type"]
            leaf = jsonschema.exceptions.best_match(typed or err.context)
        described = _describe(leaf)
        if described is None:
            continue
        message, at_key, extra = described
        problems.append((tuple(leaf.absolute_path) + extra, message, at_key))
    return problems


def best_schema_error(data: Any, schema: dict[str, Any]) -> tuple[str, Any] | None:
    """The most relevant error of a JSON document ``data`` against ``schema`` (jsonschema's ``best_match``) with its
    JSON path as dotted text (``measurands.3.unit``; ``(top)`` at the root); None when ``data`` is valid."""
    import jsonschema

    err = jsonschema.exceptions.best_match(jsonschema.Draft202012Validator(schema).iter_errors(data))
    return None if err is None else (".".join(str(x) for x in err.absolute_path) or "(top)", err)


def schema_issues(data: Any, schema: dict[str, Any], marks: Marks, base: PathT = ()) -> list[Issue]:
    """Validate ``data`` (found at ``base`` in the file) against ``schema``; located issues, file order."""
    return in_file_order(marks.issue(base + path, message, key=at_key) for path, message, at_key in schema_problems(data, schema))


def nonfinite_issues(data: Any, marks: Marks, base: PathT = ()) -> list[Issue]:
    """Every number of ``data`` that is not finite (YAML ``.nan``, ``.inf``, ``-.inf``), located.

    No schema of a stand, procedure or data sheet file allows one (an infinite or undefined angle, time,
    level or uncertainty means nothing on a stand, and every comparison with NaN is false, so a NaN limit
    would silently vanish): they are refused where the file is read, whatever the schema says."""
    if isinstance(data, dict):
        return [i for k, v in data.items() for i in nonfinite_issues(v, marks, base + (k,))]
    if isinstance(data, list):
        return [i for k, v in enumerate(data) for i in nonfinite_issues(v, marks, base + (k,))]
    if isinstance(data, float) and not math.isfinite(data):
        return [marks.issue(base, f"{data!r} is not a finite number — write a finite value (no .nan, .inf)")]
    return []


def detect_kind(data: Any) -> str:
    """``"stand"`` or ``"procedure"`` from a loaded file's top-level keys (``devices``, ``steps``, or a misspelling)."""
    if not isinstance(data, dict):
        return "unknown"
    for exact in (True, False):
        for key, kind in (("devices", "stand"), ("steps", "procedure")):
            if key in data if exact else any(_nearest(k, [key]) for k in data):
                return kind
    return "unknown"


def load_validated(path: str | Path, schema: str | dict[str, Any], text: str | None = None) -> tuple[Any, Marks, str]:
    """Read (or take ``text``), parse and validate a file against ``schema`` (a ``metrostand.schemas`` schema's file
    name, or the schema itself); no number in it may be non-finite (:func:`nonfinite_issues`)."""
    if text is None:
        data, marks, text = load_yaml(path)
    else:
        data, marks = load_yaml_text(text, str(path))
    if data is None:
        raise ValidationFailed([Issue(str(path), 1, 1, "", "the file is empty (expected a YAML mapping)")])
    issues = schema_issues(data, load_schema(schema) if isinstance(schema, str) else schema, marks) + nonfinite_issues(data, marks)
    if issues:
        raise ValidationFailed(in_file_order(issues))
    return data, marks, text
