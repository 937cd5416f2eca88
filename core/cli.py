"""The ``metrostand`` command line. Sub-commands come from core and from plugins (``metrostand_commands``).

Heavy imports stay inside the commands, so ``metrostand --help`` answers fast.
"""
from __future__ import annotations

from .parallel import one_blas_thread_by_default

# One BLAS thread unless the user says otherwise, set before numpy loads: every dense problem here is
# small (32 x 32 normal equations, 10^4-row products), where OpenBLAS's threads cost more than they give
# (waking them between calls made one calibration of 33 k frames take 180 ms instead of 6 ms), and
# parallel work (Monte Carlo, compare-methods) runs in processes.
one_blas_thread_by_default()

import argparse  # noqa: E402
import os  # noqa: E402
import sys  # noqa: E402

from . import __version__  # noqa: E402


def _plugins_configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("--verbose", "-v", action="store_true", help="show the traceback of plugins that failed to load")


def _plugins_run(args: argparse.Namespace) -> int:
    from .registry import default_registry

    reg = default_registry()
    reg.verify()
    for info in reg.plugins:
        print(f"{info.name}  ({info.distribution} {info.version}, {info.module})")
        for category, keys in sorted(info.provides.items()):
            print(f"    {category.replace('_', ' ')}: {', '.join(keys)}")
    for fail in reg.failures:
        print(f"BROKEN PLUGIN {fail.name}  ({fail.distribution}, {fail.module}): {fail.error}", file=sys.stderr)
        if args.verbose and fail.traceback:
            print(fail.traceback, file=sys.stderr)
    for (category, key), owners in reg.clashes.items():
        print(f"CLASH {category[:-1].replace('_', ' ')} {key}: provided by {reg.provider(category, key)}, so neither is used "
              "— uninstall one", file=sys.stderr)
    return 1 if reg.failures or reg.clashes else 0


class Parser(argparse.ArgumentParser):
    """argparse with usage errors as one line, ``metrostand CMD: what — see 'metrostand CMD --help'``, status 2."""

    def error(self, message: str):  # type: ignore[override]
        from .errors import EXIT_USER

        self.exit(EXIT_USER, f"{self.prog}: {message} — see '{self.prog} --help'\n")


def build_parser() -> tuple[argparse.ArgumentParser, dict]:
    from .hooks import Command
    from .registry import default_registry

    parser = Parser(prog="metrostand", description="Metrology test-stand framework.",
                    epilog="Exit status: 0 success, 1 a bug (run with --debug for its traceback), 2 bad input "
                           "(one line: metrostand CMD: FILE:LINE:COL: what — what to do), 3 run aborted or calibration "
                           "failing its checks, "
                           "4 device fault, 5 replay divergence, 6 run verdict FAIL, 7 run verdict ERROR, "
                           "141 standard output closed by its reader (| head): the rest of the output dropped.")
    parser.add_argument("--version", action="version", version=f"metrostand {__version__}")
    parser.add_argument("--debug", action="store_true", help="show the traceback of any error (anywhere on the line)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    from .commands import CORE_COMMANDS

    commands: dict[str, Command] = {"plugins": Command("plugins", "list installed plugins and what they provide", _plugins_configure, _plugins_run)}
    commands.update({c.name: c for c in CORE_COMMANDS})
    from .transport import emulate

    commands["emulate"] = Command("emulate", "run a device emulator in the foreground", emulate.configure, emulate.run)
    for name, cmd in default_registry().all("commands").items():
        commands[name] = cmd
    for name in sorted(commands):
        cmd = commands[name]
        p = sub.add_parser(name, help=cmd.help, description=cmd.help)
        cmd.configure(p)
    return parser, commands


def main(argv: list[str] | None = None) -> int:
    """Run one command: the one place where errors become what the user sees (see :mod:`metrostand.errors`).

    A reader that closed standard output early is no error of the command (:mod:`metrostand.output`): the rest of
    the output goes to the null device and the status is the command's when it ended with one other than 0,
    else :data:`~metrostand.errors.EXIT_PIPE` (Python docs, "Note on SIGPIPE")."""
    from .errors import EXIT_PIPE
    from .output import DROPPED, stdout_closed

    DROPPED.clear()
    status, lost = EXIT_PIPE, False
    try:
        try:
            status = _command(argv)
        finally:
            sys.stdout.flush()  # a reader gone before the last output shows here, not at the interpreter's exit
    except BrokenPipeError:
        if not stdout_closed():
            raise
        lost = True
    if not (lost or DROPPED):
        return status
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())
    os.close(devnull)
    return status or EXIT_PIPE


def _command(argv: list[str] | None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv
    parser, commands = build_parser()
    args, extra = parser.parse_known_args([a for a in argv if a != "--debug"])
    if extra:  # argparse would name no command here; say which one, in the one-line shape
        sub = parser if not args.command else Parser(prog=f"metrostand {args.command}")
        sub.error(f"unrecognized arguments: {' '.join(extra)}")
    if not args.command:
        parser.print_help()
        return 0
    from .errors import EXIT_BUG, PluginBug, as_user_error
    from .output import stdout_closed

    name = " ".join(filter(None, (args.command, getattr(args, f"{args.command}_command", None))))
    try:
        return int(commands[args.command].run(args) or 0)
    except Exception as exc:
        if isinstance(exc, BrokenPipeError) and stdout_closed():
            raise  # not the command's error: main drops the rest of the output
        if debug:
            raise
        err = as_user_error(exc)
        if isinstance(exc, PluginBug):
            lines = exc.lines()
        elif err is None:
            first = (str(exc).strip().splitlines() or [""])[0]
            lines = [f"internal error {type(exc).__name__}: {first} — this is a bug in metrostand "
                     "or a plugin; run again with --debug for the traceback and report it"]
        else:
            lines = err.lines()
        for line in lines + list(getattr(exc, "__notes__", ())):  # notes: later failures the command added (run --archive)
            print(f"metrostand {name}: {line}", file=sys.stderr)
        return EXIT_BUG if err is None else err.status


if __name__ == "__main__":
    sys.exit(main())
