"""``metrostand emulate NAME [--listen ADDR] [--settings FILE] [--list]``: run a device emulator in the foreground.

Emulators come from the plugins' ``metrostand_emulators`` hook. ``--settings`` is a YAML/JSON file of
emulator settings (speed, faults schedule, register map, sensor model ...).
"""
from __future__ import annotations

import argparse


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("name", nargs="?", help="emulator name (see --list)")
    p.add_argument("--listen", help="address to serve on: host:port, or 'pty' for the serial emulators")
    p.add_argument("--settings", help="YAML or JSON file with the emulator's settings")
    p.add_argument("--list", action="store_true", help="list the available emulators")


def run(args: argparse.Namespace) -> int:
    from ..errors import UserError
    from ..registry import default_registry

    emulators = default_registry().all("emulators")
    if args.list or not args.name:
        for name, emu in sorted(emulators.items()):
            print(f"{name:20s} {emu.help} (default --listen {emu.default_listen})")
        return 0 if args.list else 2
    emu = default_registry().emulator(args.name)
    settings = {}
    if args.settings:
        from ..validation import load_yaml

        settings = load_yaml(args.settings)[0] or {}
        if not isinstance(settings, dict):
            raise UserError(f"expected a mapping of emulator settings, got {type(settings).__name__}", file=args.settings)
    emu.serve(args.listen or emu.default_listen, settings)
    return 0
