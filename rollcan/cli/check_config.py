"""`rollcan check-config`: a gateway config validated against its DBC, and its mapping."""

from __future__ import annotations

import argparse

from rollcan.cli.errors import user_errors


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "check-config", help="validate a gateway config against its DBC, print the mapping"
    )
    p.add_argument("config", metavar="FILE", nargs="?", help="gateway TOML (default: defaults)")
    p.add_argument("--json", action="store_true", help="the resolved config as JSON")
    p.set_defaults(func=handle)


def handle(args: argparse.Namespace) -> int:
    from rollcan.gateway.config import describe, load_config
    from rollcan.vehicle import ConfigError

    with user_errors(ConfigError):
        config = load_config(args.config)
    if args.json:
        from rollcan.jsonable import dumps

        print(dumps(config))
    else:
        print(describe(config))
    return 0
