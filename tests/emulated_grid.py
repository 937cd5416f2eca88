"""The small grid procedure and the emulated stand files the whole-run fault tests share (transient and
persistent faults, power cycle, teardown, a closed stdout, the archive's live registration)."""
from __future__ import annotations

from pathlib import Path

import yaml

STANDS = Path(__file__).resolve().parents[1] / "procedures" / "stands"
FRAMES = 4
GRID = f"""name: fault_grid
parameters: {{}}
steps:
  - light: {{on: true, level: 1.0}}
  - select_fov: {{fov: 1}}
  - grid: {{half_width_deg: 0.5, step_deg: 0.5, frames: {FRAMES}, settle_s: 0.0, test_every: 0}}
  - light: {{on: false}}
"""
POINTS = 9
# The stands' own reply timeout (1 s) is kept: the emulators' threads share the interpreter with the driver and
# a 1 kHz telemetry stream, and on a loaded host their answers came 0.3-0.5 s late; with the 0.2 s these tests
# once cut to, three late answers in a row after the injected fault exhausted the retries
# ([modbus_rtu-corrupt] failed about once in ten under a parallel suite; RTU passes each exchange through a
# pty relay thread as well).
TIMEOUT_S = 1.0
QUICK_TIMEOUT_S = 0.2  # for a device that fails for good (its every attempt times out): the fault shows quicker


def grid_files(tmp_path: Path, stand: str, device: str | None = None, schedule=(), quick=()) -> tuple[Path, Path]:
    """The grid procedure and a copy of ``emu_<stand>.yaml`` with ``schedule`` in ``device``'s emulator settings
    and the reply timeouts of the devices in ``quick`` cut to 0.2 s."""
    proc = tmp_path / "grid.yaml"
    proc.write_text(GRID)
    data = yaml.safe_load((STANDS / f"emu_{stand}.yaml").read_text())
    for name, dev in data["devices"].items():
        assert dev["settings"]["timeout_s"] == TIMEOUT_S, (stand, name)
        if name in quick:
            dev["settings"]["timeout_s"] = QUICK_TIMEOUT_S
    if device:
        data["devices"][device]["settings"]["emulator"]["faults"] = list(schedule)
    path = tmp_path / f"emu_{stand}.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return proc, path
