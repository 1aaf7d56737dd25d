"""`rollcan evaluate`: a replay's estimates against the simulator's truth."""

from __future__ import annotations

import argparse
from pathlib import Path

from rollcan.cli.common import fields, non_negative
from rollcan.cli.errors import user_errors


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "evaluate", help="compare a replay's estimates with the simulator's truth"
    )
    p.add_argument(
        "replay_dir",
        metavar="DIR",
        help="output directory of `rollcan replay` (its estimates.csv, .parquet or .mcap)",
    )
    p.add_argument("truth", metavar="TRUTH.csv", help="truth CSV of `rollcan simulate`")
    p.add_argument(
        "--skip",
        type=non_negative,
        metavar="S",
        help="seconds left out at the start, while the filters settle (default: 1, as in the "
        "demo and the paper's study: rollcan.offline.evaluate.DEFAULT_SKIP)",
    )
    p.add_argument("--json", action="store_true", help="the figures as JSON")
    p.set_defaults(func=handle)


def handle(args: argparse.Namespace) -> int:
    from rollcan.offline.evaluate import DEFAULT_SKIP, estimates_path, evaluate, format_table

    skip = DEFAULT_SKIP if args.skip is None else args.skip
    # evaluate() says what is wrong with the files in a ValueError: not told apart from
    # one of a bug until it raises a type of its own.
    with user_errors(FileNotFoundError, ValueError):
        result = evaluate(estimates_path(args.replay_dir), args.truth, skip=skip)
    title = Path(args.truth).name.removesuffix(".truth.csv")
    if args.json:
        from rollcan.jsonable import dumps

        print(dumps({"scenario": title, **fields(result)}))
    else:
        print(format_table(result, title))
    return 0
