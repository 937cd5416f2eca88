"""An in-test plugin that measures what it is told to, for the verdict tests (``Registry(extra_plugins=[verdict_plugin])``).

- analysis ``fixed_value``: reports ``offset_mm`` = ``args.value`` and ``spread_mm`` = ``args.spread`` (a
  mapping label -> mm, default ``{"a": 0.0}``; ``null``: not applicable); ``offset_mm`` declares its uncertainty
  and reports u = ``args.u`` with k = ``args.k`` (default 2) when ``args.u`` is given (else none: U unknown);
- analysis ``broken``: raises (what a buggy analysis does);
- step ``probe: {value: X, u: Y}``: its message command's handler reports ``probe_mm`` = X through ``Runner.measure``,
  with standard uncertainty Y (k 2) when given.
"""
from __future__ import annotations

from typing import Any, Iterator

from metrostand.hooks import Analysis, Measurement, MessageCommand, StepType, hookimpl
from metrostand.steps import NUM, num, obj


def _fixed(points: list, ctx: Any) -> dict[str, Any]:
    u = {"offset_mm": {"u": ctx.args["u"], "k": ctx.args.get("k", 2.0)}} if "u" in ctx.args else {}
    return {"measurements": {"offset_mm": ctx.args["value"], "spread_mm": ctx.args.get("spread", {"a": 0.0})}, "uncertainties": u}


def _broken(points: list, ctx: Any) -> dict[str, Any]:
    raise RuntimeError("the analysis fell over")


def _probe(body: dict[str, Any], ctx: Any) -> Iterator[Any]:
    yield ctx.msg("probe", value=num(ctx, body["value"], "value"), u=num(ctx, body["u"], "u") if "u" in body else None)


@hookimpl
def metrostand_analyses() -> list[Analysis]:
    return [Analysis("fixed_value", "acceptance", _fixed, "reports args.value as offset_mm (test)",
                     measurements=(Measurement("offset_mm", "mm", uncertainty=True), Measurement("spread_mm", "mm", ("label",)))),
            Analysis("broken", "acceptance", _broken, "raises (test)", measurements=(Measurement("broken_mm", "mm"),))]


@hookimpl
def metrostand_step_types() -> list[StepType]:
    return [StepType("probe", obj({"value": NUM, "u": NUM}, ("value",)), _probe, "measure probe_mm = value (test)",
                     (Measurement("probe_mm", "mm", uncertainty=True),))]


@hookimpl
def metrostand_message_commands() -> list[MessageCommand]:
    return [MessageCommand("probe", lambda runner, m: runner.measure(m, "probe_mm", m.args["value"], u=m.args["u"]),
                           plan=lambda m, check: 0.0)]
