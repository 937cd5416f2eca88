"""``metrostand emulate`` runs an emulator in the foreground that a driver then talks to."""
import re
import subprocess
import sys
import threading

import pytest
import yaml

from metrostand.conformance import recording_context
from metrostand.plugins.modbus_turntable.driver import ModbusTurntable
from metrostand.plugins.modbus_turntable.pty_pair import PtyPair


def _start(*args):
    proc = subprocess.Popen([sys.executable, "-m", "metrostand.cli", "emulate", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    line = proc.stdout.readline()
    return proc, line


@pytest.mark.parametrize("name", ["scpi_turntable", "modbus_turntable", "star_simulator"])
def test_emulate_serves_a_driver(name):
    proc, line = _start(name, "--listen", "127.0.0.1:0")
    try:
        assert "emulator" in line, proc.stderr.read()
        ctx, _ = recording_context("dut")
        if name == "modbus_turntable":
            port = int(re.search(r"'port': (\d+)", line).group(1))
            dev = ModbusTurntable({"host": "127.0.0.1", "port": port}, ctx)
        else:
            url = re.search(r"(socket://\S+)", line).group(1)
            from metrostand.plugins.scpi_turntable.driver import ScpiTurntable
            from metrostand.plugins.star_simulator.driver import StarSimulator

            dev = (ScpiTurntable if name == "scpi_turntable" else StarSimulator)({"url": url}, ctx)
        assert dev.identify().vendor
        dev.close()
    finally:
        proc.terminate()
        proc.wait(5)


def test_emulate_lists_and_rejects_unknown():
    out = subprocess.run([sys.executable, "-m", "metrostand.cli", "emulate", "--list"], capture_output=True, text=True)
    assert out.returncode == 0 and "modbus_turntable" in out.stdout and "telemetry_sensor" in out.stdout
    bad = subprocess.run([sys.executable, "-m", "metrostand.cli", "emulate", "nope"], capture_output=True, text=True)
    assert bad.returncode == 2 and "nope" in bad.stderr


def _moves_on_rtu(serial_port: str) -> None:
    """A Modbus RTU driver on ``serial_port`` identifies the emulated table and moves it."""
    ctx, _ = recording_context("table")
    table = ModbusTurntable({"transport": "rtu", "serial_port": serial_port, "timeout_s": 1.0}, ctx)
    try:
        assert table.identify().vendor == "Metrostand-emu"
        table.move_to({"outer": 1.5, "inner": -2.0}).wait(10)
        assert table.position() == pytest.approx({"outer": 1.5, "middle": 0.0, "inner": -2.0}, abs=1e-4)
    finally:
        table.close()


def test_emulate_modbus_rtu_on_a_pty_pair(tmp_path):
    """``--listen pty``: RTU on one end of the emulator's own pty pair; it prints the driver's end."""
    settings = tmp_path / "emu.yaml"
    settings.write_text("speed: 20\nsettle_s: 0.05\n")
    proc, line = _start("modbus_turntable", "--listen", "pty", "--settings", str(settings))
    try:
        found = re.search(r"'serial_port': '(/dev/\S+)'", line)
        assert found and "'transport': 'rtu'" in line, (line, proc.stderr.read())
        _moves_on_rtu(found.group(1))
    finally:
        proc.terminate()
        proc.wait(5)


def test_emulate_modbus_rtu_on_a_given_serial_port(tmp_path):
    """``serial_port`` in the settings: RTU on that port; the driver opens the line's other end."""
    before = set(threading.enumerate())
    with PtyPair() as line:
        settings = tmp_path / "emu.yaml"
        settings.write_text(yaml.safe_dump({"serial_port": line.a, "speed": 20, "settle_s": 0.05}))
        proc, banner = _start("modbus_turntable", "--settings", str(settings))
        try:
            assert f"serving RTU on {line.a}" in banner, (banner, proc.stderr.read())
            _moves_on_rtu(line.b)
        finally:
            proc.terminate()
            proc.wait(5)
    assert set(threading.enumerate()) <= before, "threads left running"
