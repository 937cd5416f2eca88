"""Plain engine messages: a procedure compiles to a stream of these, the runner executes them.

Like bluesky's ``Msg``: ``command`` names what to do, ``device`` which stand device does it (or
``None``), ``args`` the parameters (angles in deg, times in s), ``step_path`` where in the procedure
file the message came from (``steps[2].loop[n=1].steps[1].grid``), ``point`` the run-wide point
number (``seq``) of the point the message belongs to, ``None`` outside points.

Commands the core runner knows:

=============== ======== ==========================================================================
command         device   args
=============== ======== ==========================================================================
``move``        stage    ``targets`` {axis: deg}; waits until on target
``sleep``       --       ``seconds`` on the stand clock (settle)
``rate_start``  stage    ``rates`` {axis: deg/s}; ramps, waits until each axis runs at its rate
``rate_hold``   stage    ``seconds``: waits until the stage has run that long at its rates
``rate_stop``   stage    ``axes`` [axis]; ramps them down, waits until at rest
``capture``     sensor   ``frames``; the stage angles are read just before
``light``       light    ``on`` (bool) and/or ``level`` (0..1)
``point_begin`` --       ``tags``: the point's free tags (``index``, ``role``, and plugins' own)
``point_end``   --       --
``checkpoint``  --       ``label``
``analysis``    --       ``name``, ``json`` (path or None), ``args``
``report``      --       ``path`` (or None), ``title``
=============== ======== ==========================================================================

Plugins add their own commands with their handlers (:class:`metrostand.hooks.MessageCommand`, the
``metrostand_message_commands`` hook), which the runner, the plan checks and resume then know too.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any


@dataclass(slots=True)
class Msg:
    command: str
    device: str | None = None
    args: dict[str, Any] = field(default_factory=dict)
    step_path: str = ""
    point: int | None = None

    def where(self) -> str:
        """Human form of the message's origin: ``step steps[2].grid, point 17``."""
        return f"step {self.step_path}" + ("" if self.point is None else f", point {self.point}")


CORE_COMMANDS = frozenset({"move", "sleep", "rate_start", "rate_hold", "rate_stop", "capture", "light", "point_begin",
                           "point_end", "checkpoint", "analysis", "report"})
DEVICE_COMMANDS = frozenset({"move", "capture", "light", "rate_start", "rate_stop"})
