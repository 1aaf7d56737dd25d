"""`rollcan commission`: a config's mapping checked against a recorded drive."""

from __future__ import annotations

import argparse

from rollcan.cli.common import add_config_argument, output_dir, output_file
from rollcan.cli.errors import user_errors


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "commission",
        help="check a config's mapping against a recorded drive; write the corrected config",
    )
    p.add_argument("log", help="an ordinary drive (30 s to 10 min, turns both ways), any log")
    add_config_argument(p)
    p.add_argument(
        "-o", "--output", metavar="FIXED.toml", help="write the corrected config (default: none)"
    )
    p.add_argument("--json", action="store_true", help="the findings and evidence as JSON")
    p.add_argument(
        "--plot", metavar="DIR", help="write the relations' figure into DIR (default: none)"
    )
    p.set_defaults(func=handle)


def handle(args: argparse.Namespace) -> int:
    from rollcan.offline.commission.command import run
    from rollcan.offline.commission.fix import FixError
    from rollcan.offline.logfile import LogError
    from rollcan.offline.replay import OutputError
    from rollcan.vehicle import ConfigError

    output = output_file(args.output) if args.output else None
    plot_dir = output_dir(args.plot) if args.plot else None
    with user_errors(ConfigError, LogError, FixError, OutputError, FileNotFoundError):
        status, text = run(args.log, args.config, output, args.json, plot_dir)
    print(text)
    return status
