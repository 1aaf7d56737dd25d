"""`rollcan simulate`: a reference scenario's CAN log, truth CSV and sidecar."""

from __future__ import annotations

import argparse
import sys

from rollcan.cli.common import non_negative, output_dir
from rollcan.cli.errors import UsageError

_VEHICLES = "1 Ford Escort, 2 BMW 320i, 3 VW Vanagon"
"""CommonRoad's parameter sets by number (rollcan.sim.plant.VEHICLE_NAMES, the `sim` extra)."""


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "simulate", help="write a reference scenario: CAN log, truth CSV, JSON sidecar"
    )
    p.add_argument("scenario", nargs="?", help="scenario name (see --list)")
    p.add_argument(
        "-o", "--output", metavar="DIR", default=".", help="output directory (default: .)"
    )
    p.add_argument("--list", action="store_true", help="list the scenarios and exit")
    p.add_argument(
        "--vehicle",
        type=int,
        choices=(1, 2, 3),
        default=3,
        help=f"CommonRoad vehicle: {_VEHICLES} (default: %(default)s)",
    )
    p.add_argument("--seed", type=int, default=0, help="sensor-noise seed (default: 0)")
    p.add_argument(
        "--format",
        choices=("log", "asc", "blf"),
        default="log",
        help="log format: candump -L .log, Vector .asc or .blf (default: log)",
    )
    p.add_argument("--no-roll-rate", action="store_true", help="omit the roll-rate gyro (IMU_ROLL)")
    p.add_argument(
        "--load",
        nargs=2,
        type=non_negative,
        metavar=("KG", "M"),
        help="extra mass on the body: KG kilograms M metres above the roof (default: none)",
    )
    p.add_argument(
        "--sensors",
        choices=("default", "production"),
        default="default",
        help="sensor profile: default (fine steps, roll-rate gyro; the default) or production "
        "(a production chassis bus: coarse steps, 50 Hz wheel speeds, no roll-rate gyro)",
    )
    p.set_defaults(func=handle)


def handle(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from rollcan.sim.plant import Load
    from rollcan.sim.scenarios import SCENARIOS, generate
    from rollcan.sim.sensors import PROFILES

    if args.list:
        width = max(map(len, SCENARIOS))
        for name, (description, _factory) in SCENARIOS.items():
            print(f"{name:{width}s}  {description}")
        return 0
    if args.scenario not in SCENARIOS:
        what = f"unknown scenario {args.scenario!r}" if args.scenario else "no scenario given"
        raise UsageError(f"{what}; known: {', '.join(SCENARIOS)}")
    files = generate(
        args.scenario,
        output_dir(args.output),
        progress=None if args.quiet else "stderr",
        seed=args.seed,
        fmt=args.format,
        vehicle=args.vehicle,
        load=None if args.load is None else Load.on_roof(args.vehicle, *args.load),
        sensors=replace(
            PROFILES[args.sensors],
            roll_rate=PROFILES[args.sensors].roll_rate and not args.no_roll_rate,
        ),
    )
    print(f"{files.log}\n{files.truth}\n{files.sidecar}")
    if not args.quiet:
        print(f"simulated {args.scenario} in {files.seconds:.1f} s", file=sys.stderr)
    return 0
