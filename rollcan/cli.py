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


# --- gateway: run, check-config (issue 4) -----------------------------------------------


def _add_run(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("run", help="run the gateway daemon on a CAN bus")
    p.add_argument("--config", metavar="FILE", help="gateway TOML (default: built-in defaults)")
    p.add_argument("--interface", help="python-can interface, overrides [bus] interface")
    p.add_argument("--channel", help="bus channel, overrides [bus] channel")
    p.add_argument("--bitrate", type=int, help="bit rate, bit/s, overrides [bus] bitrate")
    p.add_argument(
        "--exit-on-bus-error",
        action="store_true",
        default=None,
        help="exit with status 1 on a bus error instead of reopening the bus",
    )
    p.set_defaults(func=_cmd_run)


def _cmd_run(args: argparse.Namespace) -> int:
    from rollcan.gateway.daemon import run

    return run(
        args.config,
        interface=args.interface,
        channel=args.channel,
        bitrate=args.bitrate,
        exit_on_error=args.exit_on_bus_error,
    )


def _add_check_config(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "check-config", help="validate a gateway config against its DBC, print the mapping"
    )
    p.add_argument("config", metavar="FILE", nargs="?", help="gateway TOML (default: defaults)")
    p.set_defaults(func=_cmd_check_config)


def _cmd_check_config(args: argparse.Namespace) -> int:
    from rollcan.gateway.config import describe, load_config
    from rollcan.vehicle import ConfigError

    try:
        config = load_config(args.config)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(describe(config))
    return 0


_SUBCOMMANDS += [_add_run, _add_check_config]


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the `rollcan` console script; returns the exit status."""
    args = build_parser().parse_args(argv)
    logging.basicConfig(
        level=logging.WARNING - 10 * min(args.verbose + 1, 2),
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
        stream=sys.stderr,
    )
    return int(args.func(args) or 0)
