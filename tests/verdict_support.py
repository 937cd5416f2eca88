"""What the verdict tests share: a procedure on the sensor-less sim stand and its run through the real engine."""
from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from metrostand.registry import Registry
from metrostand.runlog import RunLogReader
from metrostand.session import run_procedure

STAND = Path(__file__).parent / "engine_files" / "stand_sim_nosensor.yaml"


def fixed_value(**args: Any) -> dict:
    """The step of ``verdict_plugin``'s ``fixed_value`` analysis: its value the procedure parameter ``value``."""
    return {"analysis": {"name": "fixed_value", "args": {"value": "${value}", **args}}}


def procedure(tmp_path: Path, limits: dict, steps: list | None = None, name: str = "p.yaml") -> Path:
    """A procedure on the sensor-less sim stand: light on, a move, the given steps (default: :func:`fixed_value`),
    light off."""
    steps = steps if steps is not None else [fixed_value()]
    doc = {"name": "verdict_test", "parameters": {"value": {"type": "float", "default": 0.0}}, "limits": limits,
           "steps": [{"light": {"on": True}}, {"move": {"outer": 1.0}}, *steps, {"light": {"on": False}}]}
    path = tmp_path / name
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def run(tmp_path: Path, registry: Registry, proc: Path, value: float, out: str = "r.mcap") -> dict:
    """The run's verdict, checked to be the one its run log holds."""
    result, log = run_procedure(proc, STAND, registry=registry, out=tmp_path / out, sets={"value": value}, seed=1,
                                echo=lambda s: None, serial="UUT-7")
    assert RunLogReader(log).verdict() == result.verdict  # the run log holds the verdict as the run had it
    return result.verdict
