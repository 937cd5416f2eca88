"""What the budget, certificate and history tests share: a rate-table stand whose one Type B input is the local g
(200 mGal, a normal gravity formula), and a command run with its output."""
from __future__ import annotations

from metrostand import cli

GRAVITY_INPUT = """uncertainty:
  inputs:
    - {id: site.gravity, quantity: gravity, distribution: normal, standard_uncertainty: 200, unit: mGal, source: "normal gravity formula"}
"""
RATE_TABLE_STAND = "name: imu_rate_table\ndevices:\n  turntable: {kind: turntable, plugin: sim}\n" + GRAVITY_INPUT


def run_cli(capsys, *argv: object) -> tuple[int, str, str]:
    """``metrostand ARGV`` (each argument as a string): exit status, standard output, standard error."""
    capsys.readouterr()
    code = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err
