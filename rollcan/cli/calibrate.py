"""`rollcan calibrate`: the roll model and cornering stiffnesses fitted to a drive."""

from __future__ import annotations

import argparse
from pathlib import Path

from rollcan.cli.common import add_config_argument, fields, output_file
from rollcan.cli.errors import RollcanError, user_errors


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "calibrate",
        help="fit the 1-DOF roll coefficients and cornering stiffnesses to a linear-range log",
    )
    p.add_argument("log", help="a linear-range drive with roll-rate sensor, any python-can log")
    add_config_argument(p)
    p.add_argument(
        "-o", "--output", metavar="FILE", help="write the calibrated vehicle TOML (default: none)"
    )
    p.add_argument("--json", action="store_true", help="the fit and its figures as JSON")
    p.set_defaults(func=handle)


def handle(args: argparse.Namespace) -> int:
    from rollcan.gateway.config import load_config
    from rollcan.offline.calibrate import (
        CalibrationRefused,
        calibrate,
        format_report,
        write_vehicle,
    )
    from rollcan.offline.logfile import LogError
    from rollcan.vehicle import ConfigError

    output = output_file(args.output) if args.output else None  # before the fit, not after
    if not Path(args.log).is_file():
        raise RollcanError(f"no such log file: {args.log}")
    try:
        with user_errors(ConfigError, LogError):
            result = calibrate(
                args.log, load_config(args.config), progress=None if args.quiet else "stderr"
            )
    except CalibrationRefused as exc:
        raise RollcanError(f"calibration refused ({exc.reason}): {exc}") from exc
    written = write_vehicle(result, output) if output is not None else None
    if args.json:
        from rollcan.estimation.adaptation import roll_parameters
        from rollcan.jsonable import dumps

        gain, w_n, zeta = roll_parameters(result.coefficients)
        derived = {"K": gain, "w_n": w_n, "zeta": zeta, "I_eq": result.I_eq}
        derived |= {"k_phi": result.k_phi, "c_phi": result.c_phi}
        print(dumps({**fields(result), "roll_model": derived, "written": written}))
        return 0
    print(format_report(result))
    if written is not None:
        print(f"wrote {written}")
    return 0
