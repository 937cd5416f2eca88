"""Run-level checks of a stand whose devices start their own emulators (``emulator:`` settings).

:func:`run_emulated` runs a procedure through the engine exactly as ``metrostand run`` does, but keeps
the built drivers, so a test reaches each device's emulator afterwards (its table, fault plan, lamp
state) and can inject faults on command at the start of given points. A device fault, an abort or the plan's
refusal does not raise: it is returned in :attr:`EmulatedRun.error` (the engine's teardown has run by then;
after a refusal no device was sent any motion command).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from ..plan import LimitViolation
from ..runner import RunAborted
from ..session import StandNotStarted, run_procedure
from ..stand import load_stand
from ..status import DeviceError

Action = Callable[[dict[str, Any]], None]


@dataclass
class EmulatedRun:
    devices: dict[str, Any]  # the built drivers by device name; ``.emulator`` is each one's emulator
    path: Path
    result: Any = None  # RunResult when the run completed
    error: DeviceError | StandNotStarted | RunAborted | LimitViolation | None = None  # StandNotStarted: at its start
    fired: list[int] = field(default_factory=list)  # points whose actions ran

    def emulator(self, device: str) -> Any:
        return self.devices[device].emulator

    def faults(self, device: str) -> Any:
        """The fault plan of a device's emulator (a turntable's is its table's)."""
        emu = self.emulator(device)
        return emu.table.faults if hasattr(emu, "table") else emu.faults


def run_emulated(procedure: str | Path, stand: str | Path, out: str | Path, *, sets: dict[str, Any] | None = None,
                 seed: int | None = 0, at_point: dict[int, Action] | None = None, resume: str | Path | None = None,
                 registry: Any = None, on_message: Callable[[Any], None] | None = None) -> EmulatedRun:
    """Run ``procedure`` on ``stand``; ``at_point[k](devices)`` runs as point ``k`` begins (fault injection);
    ``on_message(msg)`` is called before the runner executes each message (an operator's Ctrl-C there)."""
    from ..registry import default_registry
    registry = registry or default_registry()
    spec = load_stand(stand, registry)
    devices: dict[str, Any] = {}

    def keep(name: str, factory: Callable) -> Callable:
        def make(settings: dict[str, Any], ctx: Any) -> Any:
            devices[name] = factory(settings, ctx)
            return devices[name]
        return make

    factories = {name: keep(name, kind.factory) for name, kind in spec.kinds.items()}
    actions = dict(at_point or {})
    run = EmulatedRun(devices, Path(out))

    def each(m: Any) -> None:
        if m is not None and m.command == "point_begin" and m.point in actions:
            run.fired.append(m.point)
            actions.pop(m.point)(devices)
        if on_message is not None:
            on_message(m)

    try:
        run.result, _ = run_procedure(procedure, stand, registry=registry, out=out, sets=sets, seed=seed, resume=resume,
                                      factories=factories, on_message=each, echo=lambda s: None)
    except (DeviceError, StandNotStarted, RunAborted, LimitViolation) as exc:
        run.error = exc
    return run
