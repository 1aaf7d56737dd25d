"""`rollcan vehicle-from-spec`: a vehicle file from the car's data sheet."""

from __future__ import annotations

import argparse
from pathlib import Path

from rollcan.cli.common import output_file
from rollcan.cli.errors import user_errors


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "vehicle-from-spec",
        help="derive a vehicle file from a data sheet (masses, springs, dampers, tyres)",
    )
    p.add_argument("spec", metavar="SPEC", help="data-sheet TOML ([spec] table)")
    p.add_argument(
        "-o", "--output", metavar="FILE", help="write the vehicle TOML here (default: stdout)"
    )
    p.set_defaults(func=handle)


def handle(args: argparse.Namespace) -> int:
    from rollcan.spec_sheet import load_spec, vehicle_from_spec
    from rollcan.vehicle import ConfigError, vehicle_to_toml

    with user_errors(ConfigError):
        vehicle = vehicle_from_spec(load_spec(args.spec))
    text = f"# derived from {args.spec} by rollcan vehicle-from-spec\n{vehicle_to_toml(vehicle)}"
    if args.output:
        from rollcan.files import write_atomic

        write_atomic(output_file(args.output), text)
        where = Path(args.output).resolve()
        print(
            f"wrote {where}: the vehicle file of {vehicle.name!r} (mass {vehicle.mass:.0f} kg, "
            f"track {vehicle.track:.3f} m, CG height {vehicle.cg_height:.3f} m), derived from "
            f'{args.spec}; a gateway config takes it as vehicle = "{where}"'
        )
    else:
        print(text, end="")
    return 0
