"""A run that ended in a device fault replays to the same fault: exit 0, "same device fault", "same verdict (ERROR)".

The run's engine logs the call that raised (``raised`` on ``/device/<name>/events``, with the step and point).
Replayed through the drivers (byte-level replay factories), each driver raises the fault again from the recorded
bytes: a garbled reply and a silent controller (SCPI table), a sensor that stops streaming (telemetry), and the
same faults and a refusal on the Modbus TCP table (a real pymodbus server on 127.0.0.1: a garbled frame, no answer,
an exception response, each re-parsed by pymodbus' framer from the recorded frames) and the CANopen table (CiA 402
drives on a python-can virtual bus: a bad SDO frame, no SDO response, an SDO abort, re-parsed by canopen's SDO
client). Replayed by core's generic devices (a registry whose plugins register no replay factory), the recorded call
raises the recorded fault. Emulated stands (in-process emulators), a fault armed as point 4 begins.
"""
from __future__ import annotations

import importlib.metadata as md
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest

from metrostand.conformance.runs import run_emulated
from metrostand.registry import Registry
from metrostand.replay import replay
from metrostand.runlog import RunLogReader

sys.path.insert(0, str(Path(__file__).parent))
from emulated_grid import POINTS, grid_files  # noqa: E402

AT = 4
FAULTS = {  # name: stand (emu_<stand>.yaml), device, fault kind, what the run's error says
    "garbled_reply": ("serial", "turntable", "corrupt", "garbled reply"),
    "silent_controller": ("serial", "turntable", "no_reply", "no reply"),
    "sensor_timeout": ("serial", "sensor", "no_reply", "no frame"),
    "modbus_garbled_frame": ("modbus", "turntable", "corrupt", "no valid reply"),
    "modbus_silent_controller": ("modbus", "turntable", "no_reply", "no valid reply"),
    "modbus_exception": ("modbus", "turntable", "protocol_error", "Modbus exception 4 (device failure)"),
    "canopen_bad_sdo_frame": ("canopen", "turntable", "corrupt", "SDO: Unexpected response"),
    "canopen_silent_drive": ("canopen", "turntable", "no_reply", "No SDO response received"),
    "canopen_sdo_abort": ("canopen", "turntable", "protocol_error", "SDO abort 0x08000020"),
}
BYTE_LEVEL = ("scpi_turntable", "modbus_turntable", "canopen_turntable", "star_simulator", "telemetry_sensor")
KINDS = {"serial": "turntable/scpi", "modbus": "turntable/modbus", "canopen": "turntable/canopen"}


@pytest.fixture(scope="module", params=list(FAULTS))
def faulted(request, tmp_path_factory):
    stand_name, device, kind, says = FAULTS[request.param]
    tmp = tmp_path_factory.mktemp(request.param)
    proc, stand = grid_files(tmp, stand_name, quick=("turntable",) if device == "turntable" else ())

    def arm(devices):
        emu = devices[device].emulator
        (emu.table.faults if hasattr(emu, "table") else emu.faults).inject(kind, None)

    run = run_emulated(proc, stand, tmp / "run.mcap", at_point={AT: arm})
    assert run.error is not None and run.error.device == device and says in str(run.error), run.error
    assert len(RunLogReader(run.path).points()) <= AT < POINTS
    assert [k for k, _ in run.faults(device).log][:1] == [kind]  # the injected fault, not another, ended the run
    return run.path, device, stand_name, says


def generic_registry() -> Registry:
    """Every installed plugin, the hardware ones without their replay factories: core's generic replay devices."""
    eps = [ep for ep in md.entry_points(group="metrostand") if ep.name not in BYTE_LEVEL]
    kinds = [SimpleNamespace(__name__=f"{name}_kinds", metrostand_device_kinds=ep.load().metrostand_device_kinds)
             for ep in md.entry_points(group="metrostand") for name in [ep.name] if name in BYTE_LEVEL]
    return Registry(extra_plugins=kinds, entry_points=eps)


def test_replay_through_the_drivers_ends_in_the_same_fault(faulted, tmp_path):
    path, device, _, says = faulted
    out = subprocess.run([sys.executable, "-m", "metrostand.cli", "replay", str(path), "--out", str(tmp_path / "replay.mcap")],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    assert f"same device fault ({device}: " in out.stdout and "same verdict (ERROR)" in out.stdout, out.stdout
    assert says in out.stdout.split("same device fault", 1)[1], out.stdout  # the driver raised the same kind of fault
    recorded, again = RunLogReader(path), RunLogReader(tmp_path / "replay.mcap")
    assert len(again.points()) == len(recorded.points())
    sent = lambda r: [d["hex"] for d in r.iter_topic(f"/transport/{device}/bytes") if d["dir"] == "tx"]  # noqa: E731
    assert sent(again) == sent(recorded)  # the driver wrote every request again, the failing ones' retries included


def test_generic_replay_ends_in_the_same_fault(faulted, tmp_path):
    path, device, stand, _ = faulted
    reg = generic_registry()
    assert reg.replay_factory(KINDS[stand], "stage").device_kind == ""  # core's, by role
    rep = replay(path, registry=reg, out=tmp_path / "replay.mcap")
    assert rep.divergence is None and rep.verdict_diffs == [] and rep.verdict == "error", rep
    assert rep.fault is not None and rep.fault.startswith(f"{device}: ") and rep.points == len(RunLogReader(path).points())
    events = [e for e in RunLogReader(tmp_path / "replay.mcap").iter_topic("/procedure/events") if e["event"] == "fault"]
    recorded = [e for e in RunLogReader(path).iter_topic("/procedure/events") if e["event"] == "fault"]
    assert events == recorded  # same device, same error, same step and point
