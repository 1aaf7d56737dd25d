"""`rollcan monitor`: a live view of rollcan's output frames on a bus."""

from __future__ import annotations

import argparse
import sys

from rollcan.cli.common import add_bus_arguments, bus_overrides, positive
from rollcan.cli.errors import RollcanError, user_errors


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "monitor", help="live view of rollcan's output frames on a bus (roll, warning, faults)"
    )
    p.add_argument(
        "--config",
        metavar="FILE",
        help="gateway TOML: its [bus] and [output] (default: built-in defaults, the bus of "
        "`rollcan run` without a config)",
    )
    add_bus_arguments(p)
    p.add_argument(
        "--duration",
        type=positive,
        metavar="S",
        help="stop after S seconds (default: when interrupted; 10 with --once)",
    )
    p.add_argument("--once", action="store_true", help="print one view once both frames came")
    p.add_argument(
        "--refresh",
        type=positive,
        metavar="S",
        help="s between redraws or lines (default: 0.2 on a terminal, else 1)",
    )
    p.set_defaults(func=handle)


def handle(args: argparse.Namespace) -> int:
    import can

    from rollcan.gateway.config import load_config, with_bus
    from rollcan.gateway.monitor import run_monitor
    from rollcan.vehicle import ConfigError

    with user_errors(ConfigError):
        config = with_bus(load_config(args.config), **bus_overrides(args))
    duration = args.duration
    if args.once and duration is None:
        duration = 10.0  # s: --once gives up when rollcan is not on the bus
    try:
        return run_monitor(
            config, sys.stdout, duration=duration, once=args.once, refresh=args.refresh
        )
    except (can.CanError, OSError, ValueError) as exc:  # python-can's, opening the bus
        raise RollcanError(
            f"cannot open {config.bus.interface} {config.bus.channel}: {exc}"
        ) from exc
