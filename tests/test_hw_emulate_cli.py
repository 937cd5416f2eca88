"""``metrostand emulate`` runs an emulator in the foreground that a driver then talks to."""
import re
import subprocess
import sys

import pytest

from metrostand.conformance import recording_context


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
            from metrostand.plugins.modbus_turntable.driver import ModbusTurntable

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
