"""The `rollcan` command line: the only place that parses arguments.

One module per subcommand (`rollcan/cli/<name>.py`, as cantools' subparsers/): its
`add_subparser(subparsers)` declares the arguments, its `handle(args) -> int` is a thin
call into the library. This module wires them: a subcommand's module is imported only
when it is the one run (or for the full help), and a handler imports the library only
when it runs.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence

from rollcan import __version__

COMMANDS = (
    "run",
    "check-config",
    "simulate",
    "replay",
    "evaluate",
    "calibrate",
    "commission",
    "vehicle-from-spec",
    "demo",
    "systemd-install",
    "status",
    "monitor",
)
"""The subcommands in the order of the help; `check-config` is `rollcan.cli.check_config`."""


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The argument parser: with every subcommand, or (`command`) with that one alone."""
    parser = argparse.ArgumentParser(
        prog="rollcan",
        description="CAN gateway for vehicle roll-state estimation and rollover warning.",
    )
    parser.add_argument("--version", action="version", version=f"rollcan {__version__}")
    loudness = parser.add_mutually_exclusive_group()
    loudness.add_argument(
        "-v",
        "--verbose",
        action="count",
        default=0,
        help="-v: info log, -vv: debug log (`run` logs info by default)",
    )
    loudness.add_argument(
        "-q",
        "--quiet",
        action="count",
        default=0,
        help="errors only: no progress line, no warnings (-q on `run`: warnings and errors)",
    )
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMANDS if command is None else (command,):
        # __import__, not importlib.import_module: so `python -X importtime` times it too.
        module = __import__(f"rollcan.cli.{name.replace('-', '_')}", fromlist=["handle"])
        module.add_subparser(subparsers)
    return parser


def _command(argv: Sequence[str]) -> str | None:
    """The subcommand `argv` runs, if only -v and -q come before it (anything else, such as
    --help, needs every subcommand's parser)."""
    for arg in argv:
        if arg in COMMANDS:
            return arg
        loudness = arg.startswith("-") and set(arg[1:]) <= {"v", "q"}
        if not (loudness or arg in ("--verbose", "--quiet")):
            return None
    return None


def log_level(command: str, verbose: int, quiet: int) -> int:
    """The logging level for `-v` (info), `-vv` (debug) and `-q` (one level quieter).

    The daemon logs info without -v: its log (journald) is what its operator reads, and
    its health lines are info. Every other command prints its results and logs warnings.
    """
    import logging

    if verbose:
        return logging.DEBUG if verbose >= 2 else logging.INFO
    base = logging.INFO if command == "run" else logging.WARNING
    return min(base + 10 * quiet, logging.ERROR)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the `rollcan` console script; returns the exit status (Exit)."""
    argv = sys.argv[1:] if argv is None else argv
    args = build_parser(_command(argv)).parse_args(argv)  # --help and bad usage exit here
    import logging

    from rollcan.cli.errors import Exit, as_user_error, internal_error

    logging.basicConfig(
        level=log_level(args.command, args.verbose, args.quiet),
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
        stream=sys.stderr,
    )
    try:
        status = int(args.func(args) or 0)
        sys.stdout.flush()  # here, where a closed pipe is caught, not at interpreter exit
        return status
    except BrokenPipeError:
        # The reader went away (`rollcan check-config | head`): stop quietly, and keep
        # Python from failing again on flushing stdout at exit.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return Exit.BROKEN_PIPE
    except KeyboardInterrupt:
        return Exit.INTERRUPTED
    except Exception as exc:
        error = as_user_error(exc, args.command)
        if error is None:  # a bug: said in one line (the daemon logs its traceback)
            return internal_error(args.command, exc)
        logging.getLogger("rollcan").debug("rollcan %s failed", args.command, exc_info=exc)
        print(f"error: {error}", file=sys.stderr)
        return error.status
