"""The ``sky`` plugin: real star-field frames to matched catalogue stars and a sky calibration.

Provides the command ``metrostand sky`` with sub-commands (``solve``: detect, plate-solve and match
frames). The image pipeline is the library plugin ``metrostand.plugins.imaging``; heavy modules load on use.
"""
from __future__ import annotations

from metrostand.hooks import Command, hookimpl


@hookimpl
def metrostand_commands() -> list[Command]:
    from .commands import configure, run

    return [Command("sky", "star-field frames: identify stars, calibrate the camera on the sky", configure, run)]
