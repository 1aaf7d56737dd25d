"""`rollcan systemd-install`: the systemd unit, networkd files and the config."""

from __future__ import annotations

import argparse


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "systemd-install",
        help="write rollcan.service, the networkd files and /etc/rollcan/rollcan.toml",
    )
    p.add_argument("--root", metavar="DIR", default="/", help="install under DIR (default /)")
    p.add_argument("--vcan", action="store_true", help="a bench on vcan0 instead of can0")
    p.add_argument("--force", action="store_true", help="replace an existing config/network")
    p.set_defaults(func=handle)


def handle(args: argparse.Namespace) -> int:
    from rollcan.gateway.systemd_files import install, report, rollcan_command

    command = rollcan_command()
    # An OSError (not root, a read-only --root) is the user's to fix: main() says it.
    done = install(args.root, vcan=args.vcan, force=args.force, command=command)
    print(report(done, args.root, command))
    return 0
