"""`rollcan run`: the gateway daemon on a CAN bus."""

from __future__ import annotations

import argparse

from rollcan.cli.common import add_bus_arguments, add_config_argument, bus_overrides
from rollcan.cli.errors import user_errors


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("run", help="run the gateway daemon on a CAN bus")
    add_config_argument(p)
    add_bus_arguments(p)
    p.add_argument(
        "--exit-on-bus-error",
        action="store_true",
        default=None,
        help="exit with status 1 on a bus error instead of reopening the bus",
    )
    p.add_argument(
        "--foxglove",
        metavar="PORT",
        nargs="?",
        type=int,
        const=8765,  # rollcan.offline.foxglove_live.DEFAULT_PORT: imported only when used
        default=None,
        help="a live view for Foxglove on ws://127.0.0.1:PORT (default port 8765; extra "
        "foxglove): the channels of estimates.mcap, each step",
    )
    p.set_defaults(func=handle)


def handle(args: argparse.Namespace) -> int:
    from rollcan.gateway.daemon import run

    view = None
    if args.foxglove is not None:
        from rollcan.offline.foxglove_live import FoxgloveLive

        with user_errors(ValueError, RuntimeError, OSError):  # no extra, the port is taken
            view = FoxgloveLive(args.foxglove)
    try:
        return run(
            args.config,
            **bus_overrides(args),
            exit_on_error=args.exit_on_bus_error,
            on_step=view.publish if view is not None else None,
        )
    finally:
        if view is not None:
            view.close()
