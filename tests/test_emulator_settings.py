"""Every emulator's settings are typed and closed: a setting it does not know is a located error, in a stand
device's ``emulator:`` block (``validate``, ``run``) and in ``metrostand emulate NAME --settings FILE``, before
anything starts (it used to be served as if it were not there: a misspelt ``settle_s`` left the default)."""
from __future__ import annotations

from pathlib import Path

import pytest

from metrostand import cli
from metrostand.registry import default_registry

STANDS = Path(__file__).resolve().parents[1] / "procedures" / "stands"
# stand, the line after which a misspelt key goes in the device's emulator block, the device
BLOCKS = {
    "scpi": ("emu_serial.yaml", "      emulator: {speed: 20, settle_s: 0.2}\n", "turntable"),
    "star_simulator": ("emu_serial.yaml", "      emulator: {}\n", "star"),
    "telemetry": ("emu_serial.yaml", "        rate_hz: 1000\n", "sensor"),
    "serial_imu": ("emu_imu_modbus.yaml", "        listen: pty\n", "imu"),
    "modbus": ("emu_modbus.yaml", "      emulator: {speed: 20, settle_s: 0.2}\n", "turntable"),
    "canopen": ("emu_canopen.yaml", "      emulator: {speed: 20, settle_s: 0.2}\n", "turntable"),
}


def _misspelt(line: str) -> str:
    """``line`` with the emulator block's key ``seting`` added (a block on one line gets it inside its braces)."""
    if line.rstrip().endswith("}"):
        return line.replace("emulator: {", "emulator: {seting: 1, ").replace(", }", "}")
    return line + " " * (len(line) - len(line.lstrip())) + "seting: 1\n"


@pytest.mark.parametrize("plugin", sorted(BLOCKS))
def test_an_unknown_key_in_a_stand_emulator_block_is_located(plugin, tmp_path, capsys):
    stand, line, device = BLOCKS[plugin]
    text = (STANDS / stand).read_text()
    assert text.count(line) >= 1
    bad = tmp_path / stand
    bad.write_text(text.replace(line, _misspelt(line), 1))
    where = next(i for i, s in enumerate(bad.read_text().splitlines(), 1) if "seting" in s)
    col = bad.read_text().splitlines()[where - 1].index("seting") + 1
    assert cli.main(["validate", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"{bad}:{where}:{col}: devices.{device}.settings.emulator.seting: unknown key 'seting'" in err[0], err


@pytest.mark.parametrize("name", sorted(default_registry().all("emulators")))
def test_emulate_refuses_a_setting_its_emulator_does_not_know(name, tmp_path, capsys):
    settings = tmp_path / "emu.yaml"
    settings.write_text("faults: []\nbogus_s: 1\n")
    assert cli.main(["emulate", name, "--listen", "127.0.0.1:0", "--settings", str(settings)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"{settings}:2:1: setting bogus_s: unknown key 'bogus_s'" in err[0] and \
        f"(the {name} emulator's settings: docs/hardware.md)" in err[0], err


@pytest.mark.parametrize("stand", sorted(p.name for p in STANDS.glob("emu_*.yaml")))
def test_the_shipped_emulated_stands_give_only_known_settings(stand, capsys):
    assert cli.main(["validate", str(STANDS / stand)]) == 0, capsys.readouterr().err
