"""`rollcan status`: a running daemon's stats file."""

from __future__ import annotations

import argparse
from pathlib import Path

from rollcan.cli.errors import Exit, RollcanError


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("status", help="print a running daemon's stats file")
    p.add_argument(
        "file",
        metavar="FILE",
        nargs="?",
        help="stats file (default: $RUNTIME_DIRECTORY/stats.json under systemd; else the "
        "first there of $XDG_RUNTIME_DIR/rollcan/stats.json (without XDG_RUNTIME_DIR: "
        "<tempdir>/rollcan-<uid>/stats.json), where `rollcan run` writes it, and "
        "/run/rollcan/stats.json, the systemd unit's)",
    )
    p.add_argument("--json", action="store_true", help="print the file's JSON as it is")
    p.set_defaults(func=handle)


def handle(args: argparse.Namespace) -> int:
    """0: running and current; 3: stopped, not written lately, written in the future, or
    its pid gone; 2: no readable stats file (missing, not a regular file, malformed)."""
    import json

    from rollcan.files import UnsafeFile
    from rollcan.gateway.stats import (
        format_status,
        is_current,
        read_stats,
        status_path,
        status_paths,
    )

    path = Path(args.file) if args.file else status_path()
    try:
        stats = read_stats(path)
    except FileNotFoundError:
        looked = [path] if args.file else status_paths()
        raise RollcanError(
            f"no stats file {' or '.join(map(str, looked))}: is rollcan running? (a "
            "config's stats_file names another: `rollcan status FILE`)"
        ) from None
    except (UnsafeFile, ValueError) as exc:  # read_stats's: names the file and what is wrong
        raise RollcanError(str(exc)) from exc
    except OSError as exc:
        raise RollcanError(f"{path}: cannot read it: {exc.strerror or exc}") from exc
    print(json.dumps(stats, indent=1) if args.json else f"{format_status(stats)}\nfile      {path}")
    return Exit.OK if is_current(stats) else Exit.NOT_RUNNING
