"""The `rollcan` command line: the only place that parses arguments.

Each subcommand is a pair: `_add_<name>(subparsers)` declares its arguments and
`_cmd_<name>(args) -> int` is a thin call into the library.
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Sequence

from rollcan import __version__


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every subcommand."""
    parser = argparse.ArgumentParser(
        prog="rollcan",
        description="CAN gateway for vehicle roll-state estimation and rollover warning.",
    )
    parser.add_argument("--version", action="version", version=f"rollcan {__version__}")
    parser.add_argument(
        "-v", "--verbose", action="count", default=0, help="more log output (-vv for debug)"
    )
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for add in _SUBCOMMANDS:
        add(subparsers)
    return parser


# --- subcommands ------------------------------------------------------------------------

_SUBCOMMANDS: list = []


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the `rollcan` console script; returns the exit status."""
    args = build_parser().parse_args(argv)
    logging.basicConfig(
        level=logging.WARNING - 10 * min(args.verbose + 1, 2),
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
        stream=sys.stderr,
    )
    return int(args.func(args) or 0)
