"""`rollcan replay`: a recorded log through the gateway's step; several logs as a fleet."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from rollcan.cli.common import add_config_argument, output_dir, positive_int
from rollcan.cli.errors import UsageError, user_errors


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "replay", help="run a recorded CAN log through the gateway's step on log time"
    )
    p.add_argument(
        "log",
        nargs="+",
        metavar="LOG",
        help="a CAN log: .log (candump -L) .asc .blf .csv .trc, .mf4 (asammdf), .gz; several "
        "logs, a DIR of logs or @LIST (a file of paths or fsspec URLs) replay a fleet into "
        "OUT/<log name>/ with OUT/fleet.json, fleet.parquet, episodes.parquet, fleet.md",
    )
    add_config_argument(p)
    p.add_argument("-o", "--output", metavar="DIR", required=True, help="output directory")
    p.add_argument(
        "--workers",
        type=positive_int,
        metavar="N",
        help="fleet: local worker processes (default: the core count)",
    )
    p.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="fleet: run the logs on this Dask distributed scheduler (tcp://HOST:8786; "
        "default: local worker processes)",
    )
    p.add_argument(
        "--estimates",
        choices=("csv", "parquet", "mcap"),
        default="csv",
        help="estimates.csv (default) or estimates.parquet (the same values, faster to "
        "write; needs pyarrow: the fleet extra) or estimates.mcap (the same values, the "
        "inputs, the warning and the faults, for Foxglove or PlotJuggler; needs mcap: the "
        "viewers extra)",
    )
    p.add_argument(
        "--per-frame",
        action="store_true",
        help="one log: feed the frames one by one (run_frames) instead of in numpy blocks; "
        "the same files, slower",
    )
    p.add_argument(
        "--channel",
        metavar="NAME",
        help="replay only this channel of a multi-channel log and write the outputs on it "
        "(default: every channel)",
    )
    p.add_argument(
        "--output-format",
        metavar="FORMAT",
        help="one log: the output log's format: log, asc, blf, csv or trc, .gz added for a "
        "compressed one but blf (default: the input's; blf for .blf.gz and .mf4)",
    )
    p.add_argument(
        "--state",
        metavar="FILE",
        help="what the estimators learnt of the car (as the daemon's state_file): loaded "
        "first if it is there, saved after (default: none, the vehicle file's model)",
    )
    p.set_defaults(func=handle)


def _one_log(logs: list[str]) -> bool:
    """One plain log file: today's replay (not a list, a directory or a URL)."""
    (log,) = logs if len(logs) == 1 else ("@",)
    return not log.startswith("@") and "://" not in log and not Path(log).is_dir()


def _fleet(args: argparse.Namespace) -> int:
    from rollcan.offline.fleet import DONE_BEFORE, FleetError, run_fleet, scan, skipped_text
    from rollcan.vehicle import ConfigError

    if args.channel or args.state or args.per_frame or args.output_format:
        raise UsageError("--channel, --state, --per-frame and --output-format are for one log")
    _needs_extra(args.estimates)
    done_before = 0

    def progress(entry: dict) -> None:
        nonlocal done_before
        what = entry["status"] + (f": {entry['reason']}" if entry["reason"] else "")
        if entry[DONE_BEFORE]:
            done_before += 1
            what = f"not replayed, done by an earlier run of this log and config ({what})"
        print(f"{entry['name']}: {what}", file=sys.stderr)

    out = output_dir(args.output)
    with user_errors(ConfigError, FleetError):
        inputs = scan(args.log, out)
        summary = run_fleet(
            inputs.logs,
            out,
            args.config,
            args.workers,
            args.scheduler,
            progress,
            estimates=args.estimates,
        )
    table = summary["table"]
    failed = sum(r["status"] == "failed" for r in table)
    left_out = (
        f"; files of the folders left out: {skipped_text(inputs.skipped)}" if inputs.skipped else ""
    )
    again = f" ({done_before} done before, not replayed)" if done_before else ""
    print(
        f"{len(table)} logs{again}, {failed} failed, {sum(r['episodes'] for r in table)} warning "
        f"episodes{left_out}; wrote {args.output}/fleet.json, fleet.parquet, episodes.parquet, "
        "fleet.md"
    )
    return 0 if not failed and all(r["status"] == "ok" for r in table) else 1


def handle(args: argparse.Namespace) -> int:
    from rollcan.gateway.config import load_config
    from rollcan.offline.logfile import LogError
    from rollcan.offline.out_lock import LockedError, out_lock
    from rollcan.offline.replay import OutputError, output_suffix, replay
    from rollcan.vehicle import ConfigError

    if not _one_log(args.log) or args.workers or args.scheduler:
        return _fleet(args)
    args.log = args.log[0]
    _needs_extra(args.estimates)
    with user_errors(ValueError):  # an --output-format the replay does not write
        output_suffix(Path(args.log), args.output_format)
    out = output_dir(args.output)
    with user_errors(ConfigError, LogError, OutputError, LockedError), out_lock(out):
        summary = replay(
            args.log,
            out,
            load_config(args.config),
            channel=args.channel,
            state_file=args.state,
            columnar=False if args.per_frame else None,
            estimates=args.estimates,
            output_format=args.output_format,
            progress=None if args.quiet else "stderr",
        )
    d = summary.as_dict()
    _report_replay(args.log, d)
    wrote = [out / d["estimates_file"], out / d["output_log"], out / "summary.json"]
    roll_model = d.get("roll_model") or {}
    unsaved = ""
    if args.state and roll_model.get("state_saved"):
        wrote.append(Path(args.state))
    elif args.state:
        why = "the warning above" if "state_saved" in roll_model else "adaptation is off"
        unsaved = f"; state file {args.state} not written ({why})"
    print(
        f"{d['frames_read']} frames read ({d['frames_decoded']} decoded, "
        f"{d['frames_ignored']} ignored, {sum(d['frames_rejected'].values())} rejected), "
        f"{d['steps']} steps, {d['log_seconds']:.1f} s of log in {d['wall_seconds']:.1f} s; "
        f"wrote {', '.join(map(str, wrote))}{unsaved}"
    )
    return 0 if summary.complete else 1


def _needs_extra(estimates: str) -> None:
    """Refuse an --estimates whose extra is not installed before any work, naming it."""
    if estimates == "mcap":
        from rollcan.offline.estimates_mcap import needs_mcap

        with user_errors(ValueError):  # its message names the viewers extra
            needs_mcap()
    elif estimates == "parquet":
        import pyarrow  # noqa: F401 (if missing, main() names the fleet extra)


def _report_replay(log: str, summary: dict, shown: int = 10) -> None:
    """What was lost of the log and what its clock did, on stderr (all of it: summary.json)."""
    damage = summary["log_file"]["damage"]
    for d in damage[:shown]:
        print(f"warning: {log}: {d['position']}: {d['what']} (lost: {d['lost']})", file=sys.stderr)
    more = len(damage) - shown + summary["log_file"]["damage_not_listed"]
    if more > 0:
        print(f"warning: {log}: {more} more damaged places (summary.json)", file=sys.stderr)
    if not summary["log_file"]["complete"]:
        unread = summary["log_file"]["bytes_unread"]
        lines = summary["log_file"]["lines_not_read"]
        print(
            f"warning: {log}: the log is damaged; its valid part was replayed"
            + (f"; {unread:,d} bytes not read" if unread else "")
            + (f"; {lines:,d} lines not read as frames" if lines else ""),
            file=sys.stderr,
        )
    anomalies = summary["time"]["anomalies"]
    for a in anomalies[:shown]:
        print(
            f"note: {log}: {a['position'] or 'frame ' + str(a['frame'])}: time {a['kind']} "
            f"(stamp {a['stamp']}, {a['jump']} s from the frame before): {a['action']}",
            file=sys.stderr,
        )
    if len(anomalies) > shown:
        print(
            f"note: {log}: {len(anomalies) - shown} more time anomalies (summary.json)",
            file=sys.stderr,
        )
