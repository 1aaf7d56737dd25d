"""`rollcan demo`: the main job on the embedded default, live, then its accuracy."""

from __future__ import annotations

import argparse

from rollcan.cli.common import output_dir
from rollcan.cli.errors import UsageError


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "demo",
        help="simulate a fishhook, play it onto a virtual bus in real time, run the daemon",
    )
    p.add_argument(
        "-o",
        "--output",
        metavar="DIR",
        default="rollcan-demo",
        help="output directory (default: %(default)s)",
    )
    p.add_argument(
        "--scenario",
        default="fishhook",
        help="scenario, one of rollcan simulate --list (default: %(default)s)",
    )
    p.add_argument(
        "--vehicle",
        choices=("calibrated", "nominal"),
        default="calibrated",
        help="the plant's calibrated vehicle file (default) or its data sheet alone",
    )
    p.set_defaults(func=handle)


def handle(args: argparse.Namespace) -> int:
    from rollcan.offline.demo import run_demo
    from rollcan.sim.scenarios import SCENARIOS

    if args.scenario not in SCENARIOS:
        raise UsageError(
            f"--scenario {args.scenario!r}: no such scenario; known: {', '.join(SCENARIOS)}"
        )
    run_demo(output_dir(args.output), args.scenario, vehicle=args.vehicle)
    return 0
