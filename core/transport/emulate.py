"""``metrostand emulate NAME [--listen ADDR] [--settings FILE] [--list]``: run a device emulator in the foreground.

Emulators come from the plugins' ``metrostand_emulators`` hook. ``--settings`` is a YAML/JSON file of
emulator settings (speed, faults schedule, register map, sensor model ...).
"""
from __future__ import annotations

import argparse
import errno
import socket
from dataclasses import replace
from typing import TYPE_CHECKING, Any

from ..errors import UserError
from ..validation import ValidationFailed, in_file_order, load_yaml, nonfinite_issues, schema_issues
from .line_server import parse_listen

if TYPE_CHECKING:
    from ..hooks import Emulator

LISTEN_ERRNOS = (errno.EADDRINUSE, errno.EADDRNOTAVAIL, errno.EACCES)
"""The errors of listening on an address that the user fixes with another ``--listen`` (busy, not this host's, a
privileged port)."""


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("name", nargs="?", help="emulator name (see --list)")
    p.add_argument("--listen", help="address to serve on: host:port, or 'pty' for the serial emulators")
    p.add_argument("--settings", help="YAML or JSON file with the emulator's settings")
    p.add_argument("--list", action="store_true", help="list the available emulators")


def read_settings(path: str, emu: Emulator) -> dict[str, Any]:
    """The settings file of ``emu`` (YAML or JSON), checked against its ``settings_schema`` and for non-finite numbers:
    one located line per wrong setting (``FILE:LINE:COL: setting NAME: what — what to do``)."""
    settings, marks, _ = load_yaml(path)
    settings = settings or {}
    if not isinstance(settings, dict):
        raise UserError(f"expected a mapping of emulator settings, got {type(settings).__name__}", file=path)
    todo = f"fix that setting (the {emu.name} emulator's settings: docs/hardware.md)"
    issues = [replace(i, path=f"setting {i.path}", message=i.message if " — " in i.message else f"{i.message} — {todo}")
              for i in schema_issues(settings, emu.settings_schema, marks) + nonfinite_issues(settings, marks)]
    if issues:
        raise ValidationFailed(in_file_order(issues))
    return settings


def run(args: argparse.Namespace) -> int:
    from ..registry import default_registry

    emulators = default_registry().all("emulators")
    if args.list or not args.name:
        for name, emu in sorted(emulators.items()):
            print(f"{name:20s} {emu.help} (default --listen {emu.default_listen})")
        return 0 if args.list else 2
    emu = default_registry().emulator(args.name)
    settings = read_settings(args.settings, emu) if args.settings else {}
    listen = args.listen or emu.default_listen
    where = f"--listen {listen}" if args.listen else f"{listen} (the default --listen of {args.name})"
    if listen and listen != "pty":
        try:
            parse_listen(listen)
        except ValueError as exc:
            raise UserError(f"{where}: {exc}", hint="give --listen HOST:PORT (port 0: any free one) or pty") from None
    try:
        emu.serve(listen, settings)
    except OSError as exc:
        if not isinstance(exc, socket.gaierror) and exc.errno not in LISTEN_ERRNOS:
            raise
        raise UserError(f"{where}: cannot listen there: {exc.strerror}",
                        hint="give --listen another address (HOST:PORT, port 0: any free one) or stop what holds it") from None
    except ValueError as exc:  # an emulator refusing a value of the settings file (a bug without one)
        if not args.settings:
            raise
        raise UserError(f"emulator settings: {exc}", file=args.settings,
                        hint=f"fix that setting (the {args.name} emulator's settings: docs/hardware.md)") from None
    return 0
