"""The paper's Table 3 in simulation: turntable method against the conventional two-step method.

Provides the command ``compare-methods``. Heavy modules load on use.
"""
from __future__ import annotations

from metrostand.hooks import Command, hookimpl


@hookimpl
def metrostand_commands() -> list[Command]:
    from . import commands

    return commands.COMMANDS
