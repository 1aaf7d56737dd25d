"""The `rollcan` command line: the only place that parses arguments.

Each subcommand is a pair: `_add_<name>(subparsers)` declares its arguments and
`_cmd_<name>(args) -> int` is a thin call into the library.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from rollcan import __version__


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every subcommand."""
    parser = argparse.ArgumentParser(
        prog="rollcan",
        description="CAN gateway for vehicle roll-state estimation and rollover warning.",
    )
    parser.add_argument("--version", action="version", version=f"rollcan {__version__}")
    loudness = parser.add_mutually_exclusive_group()
    loudness.add_argument(
        "-v",
        "--verbose",
        action="count",
        default=0,
        help="-v: info log, -vv: debug log (`run` logs info by default)",
    )
    loudness.add_argument(
        "-q",
        "--quiet",
        action="count",
        default=0,
        help="errors only: no progress line, no warnings (-q on `run`: warnings and errors)",
    )
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for add in _SUBCOMMANDS:
        add(subparsers)
    return parser


# --- argument checks ----------------------------------------------------------------------


def _non_negative(text: str) -> float:
    """An argparse type: a finite number >= 0."""
    value = float(text)
    if not (value >= 0 and value != float("inf")):
        raise argparse.ArgumentTypeError(f"{text!r}: must be a number >= 0")
    return value


def _positive(text: str) -> float:
    """An argparse type: a finite number > 0."""
    value = float(text)
    if not (value > 0 and value != float("inf")):
        raise argparse.ArgumentTypeError(f"{text!r}: must be a number > 0")
    return value


def _positive_int(text: str) -> int:
    """An argparse type: a whole number > 0."""
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value <= 0:
        raise argparse.ArgumentTypeError(f"{text!r}: must be a whole number > 0")
    return value


class UsageError(Exception):
    """A command-line value that cannot work; main() prints it and exits with status 2."""


def output_dir(path: str) -> Path:
    """`-o DIR`, made if missing; UsageError if it is a file, or cannot be made or written."""
    folder = Path(path)
    if folder.exists() and not folder.is_dir():
        raise UsageError(f"-o {path}: exists and is not a directory")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"-o {path}: cannot make the directory: {exc.strerror or exc}") from None
    if not os.access(folder, os.W_OK | os.X_OK):
        raise UsageError(f"-o {path}: the directory is not writable")
    return folder


def output_file(path: str) -> Path:
    """`-o FILE`, checked before any work: its folder must exist and be writable."""
    file = Path(path)
    if file.is_dir():
        raise UsageError(f"-o {path}: is a directory, not a file")
    parent = file.parent
    if not parent.is_dir():
        raise UsageError(f"-o {path}: no such directory {parent}")
    if not os.access(parent, os.W_OK | os.X_OK) or (file.exists() and not os.access(file, os.W_OK)):
        raise UsageError(f"-o {path}: not writable")
    return file


# --- subcommands ------------------------------------------------------------------------

_SUBCOMMANDS: list = []


# --- gateway: run, check-config --------------------------------------------------------


def _add_bus_overrides(p: argparse.ArgumentParser) -> None:
    """--interface, --channel and --bitrate: the [bus] table's values, replaced."""
    p.add_argument(
        "--interface",
        help="python-can interface, overrides [bus] interface (default: the config's, else "
        "python-can's own configuration, else udp_multicast on this host)",
    )
    p.add_argument(
        "--channel",
        help="bus channel, overrides [bus] channel (default: the config's, else the "
        "interface's: 239.74.163.2 for udp_multicast, rollcan for the others)",
    )
    p.add_argument(
        "--bitrate",
        type=int,
        help="bit rate, bit/s, overrides [bus] bitrate (default: the config's, else the "
        "interface's own)",
    )


def _add_run(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("run", help="run the gateway daemon on a CAN bus")
    p.add_argument("--config", metavar="FILE", help="gateway TOML (default: built-in defaults)")
    _add_bus_overrides(p)
    p.add_argument(
        "--exit-on-bus-error",
        action="store_true",
        default=None,
        help="exit with status 1 on a bus error instead of reopening the bus",
    )
    p.add_argument(
        "--foxglove",
        metavar="PORT",
        nargs="?",
        type=int,
        const=8765,  # rollcan.offline.foxglove_live.DEFAULT_PORT: imported only when used
        default=None,
        help="a live view for Foxglove on ws://127.0.0.1:PORT (default port 8765; extra "
        "foxglove): the channels of estimates.mcap, each step",
    )
    p.set_defaults(func=_cmd_run)


def _cmd_run(args: argparse.Namespace) -> int:
    from rollcan.gateway.daemon import run

    view = None
    if args.foxglove is not None:
        from rollcan.offline.foxglove_live import FoxgloveLive

        try:
            view = FoxgloveLive(args.foxglove)
        except (ValueError, RuntimeError, OSError) as exc:  # no extra, or the port is taken
            print(f"error: {exc}", file=sys.stderr)
            return 2
    try:
        return run(
            args.config,
            interface=args.interface,
            channel=args.channel,
            bitrate=args.bitrate,
            exit_on_error=args.exit_on_bus_error,
            on_step=view.publish if view is not None else None,
        )
    finally:
        if view is not None:
            view.close()


def _add_check_config(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "check-config", help="validate a gateway config against its DBC, print the mapping"
    )
    p.add_argument("config", metavar="FILE", nargs="?", help="gateway TOML (default: defaults)")
    p.add_argument("--json", action="store_true", help="the resolved config as JSON")
    p.set_defaults(func=_cmd_check_config)


def _cmd_check_config(args: argparse.Namespace) -> int:
    from rollcan.gateway.config import describe, load_config
    from rollcan.vehicle import ConfigError

    try:
        config = load_config(args.config)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        from rollcan.jsonable import dumps

        print(dumps(config))
    else:
        print(describe(config))
    return 0


_SUBCOMMANDS += [_add_run, _add_check_config]


# --- simulator: simulate ---------------------------------------------------------------


_VEHICLES = "1 Ford Escort, 2 BMW 320i, 3 VW Vanagon"
"""CommonRoad's parameter sets by number (rollcan.sim.plant.VEHICLE_NAMES, the `sim` extra)."""


def _add_simulate(subparsers: argparse._SubParsersAction) -> None:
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
        type=float,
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
    p.set_defaults(func=_cmd_simulate)


def _cmd_simulate(args: argparse.Namespace) -> int:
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
        print(f"error: {what}; known: {', '.join(SCENARIOS)}", file=sys.stderr)
        return 2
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


_SUBCOMMANDS.append(_add_simulate)


# --- offline: replay, evaluate ---------------------------------------------------------


def _add_replay(subparsers: argparse._SubParsersAction) -> None:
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
    p.add_argument("--config", metavar="FILE", help="gateway TOML (default: built-in defaults)")
    p.add_argument("-o", "--output", metavar="DIR", required=True, help="output directory")
    p.add_argument(
        "--workers",
        type=_positive_int,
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
    p.set_defaults(func=_cmd_replay)


def _one_log(logs: list[str]) -> bool:
    """One plain log file: today's replay (not a list, a directory or a URL)."""
    (log,) = logs if len(logs) == 1 else ("@",)
    return not log.startswith("@") and "://" not in log and not Path(log).is_dir()


def _cmd_fleet(args: argparse.Namespace) -> int:
    from rollcan.offline.fleet import DONE_BEFORE, FleetError, run_fleet, scan, skipped_text
    from rollcan.vehicle import ConfigError

    if args.channel or args.state or args.per_frame or args.output_format:
        print(
            "error: --channel, --state, --per-frame and --output-format are for one log",
            file=sys.stderr,
        )
        return 2

    done_before = 0

    def progress(entry: dict) -> None:
        nonlocal done_before
        what = entry["status"] + (f": {entry['reason']}" if entry["reason"] else "")
        if entry[DONE_BEFORE]:
            done_before += 1
            what = f"not replayed, done by an earlier run of this log and config ({what})"
        print(f"{entry['name']}: {what}", file=sys.stderr)

    try:
        out = output_dir(args.output)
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
    except (ConfigError, FleetError, ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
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


def _cmd_replay(args: argparse.Namespace) -> int:
    from rollcan.gateway.config import load_config
    from rollcan.offline.out_lock import LockedError, out_lock
    from rollcan.offline.replay import replay
    from rollcan.vehicle import ConfigError

    if not _one_log(args.log) or args.workers or args.scheduler:
        return _cmd_fleet(args)
    args.log = args.log[0]
    out = output_dir(args.output)
    try:
        with out_lock(out):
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
    except (ConfigError, FileNotFoundError, ValueError, LockedError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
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


def _add_evaluate(subparsers: argparse._SubParsersAction) -> None:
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
        type=_non_negative,
        metavar="S",
        help="seconds left out at the start, while the filters settle (default: 1, as in the "
        "demo and the paper's study: rollcan.offline.evaluate.DEFAULT_SKIP)",
    )
    p.add_argument("--json", action="store_true", help="the figures as JSON")
    p.set_defaults(func=_cmd_evaluate)


def _cmd_evaluate(args: argparse.Namespace) -> int:
    from rollcan.offline.evaluate import DEFAULT_SKIP, estimates_path, evaluate, format_table

    skip = DEFAULT_SKIP if args.skip is None else args.skip
    try:
        result = evaluate(estimates_path(args.replay_dir), args.truth, skip=skip)
    except (FileNotFoundError, ValueError, KeyError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    title = Path(args.truth).name.removesuffix(".truth.csv")
    if args.json:
        from rollcan.jsonable import dumps

        print(dumps({"scenario": title, **_fields(result)}))
    else:
        print(format_table(result, title))
    return 0


def _fields(result: object) -> dict[str, Any]:
    """A result dataclass's fields, as `jsonable` writes them."""
    from rollcan.jsonable import jsonable

    fields = jsonable(result)
    assert isinstance(fields, dict)
    return fields


_SUBCOMMANDS += [_add_replay, _add_evaluate]


# --- offline: calibrate ----------------------------------------------------------------


def _add_calibrate(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "calibrate",
        help="fit the 1-DOF roll coefficients and cornering stiffnesses to a linear-range log",
    )
    p.add_argument("log", help="a linear-range drive with roll-rate sensor, any python-can log")
    p.add_argument("--config", metavar="FILE", help="gateway TOML (default: built-in defaults)")
    p.add_argument(
        "-o", "--output", metavar="FILE", help="write the calibrated vehicle TOML (default: none)"
    )
    p.add_argument("--json", action="store_true", help="the fit and its figures as JSON")
    p.set_defaults(func=_cmd_calibrate)


def _cmd_calibrate(args: argparse.Namespace) -> int:
    from rollcan.gateway.config import load_config
    from rollcan.offline.calibrate import (
        CalibrationRefused,
        calibrate,
        format_report,
        write_vehicle,
    )
    from rollcan.vehicle import ConfigError

    output = output_file(args.output) if args.output else None  # before the fit, not after
    try:
        if not Path(args.log).is_file():
            raise FileNotFoundError(f"no such log file: {args.log}")
        result = calibrate(
            args.log, load_config(args.config), progress=None if args.quiet else "stderr"
        )
    except CalibrationRefused as exc:
        print(f"error: calibration refused ({exc.reason}): {exc}", file=sys.stderr)
        return 2
    except (ConfigError, FileNotFoundError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    written = write_vehicle(result, output) if output is not None else None
    if args.json:
        from rollcan.estimation.adaptation import roll_parameters
        from rollcan.jsonable import dumps

        gain, w_n, zeta = roll_parameters(result.coefficients)
        derived = {"K": gain, "w_n": w_n, "zeta": zeta, "I_eq": result.I_eq}
        derived |= {"k_phi": result.k_phi, "c_phi": result.c_phi}
        print(dumps({**_fields(result), "roll_model": derived, "written": written}))
        return 0
    print(format_report(result))
    if written is not None:
        print(f"wrote {written}")
    return 0


_SUBCOMMANDS.append(_add_calibrate)


def _add_commission(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "commission",
        help="check a config's mapping against a recorded drive; write the corrected config",
    )
    p.add_argument("log", help="an ordinary drive (30 s to 10 min, turns both ways), any log")
    p.add_argument("--config", metavar="FILE", help="gateway TOML (default: built-in defaults)")
    p.add_argument(
        "-o", "--output", metavar="FIXED.toml", help="write the corrected config (default: none)"
    )
    p.add_argument("--json", action="store_true", help="the findings and evidence as JSON")
    p.add_argument(
        "--plot", metavar="DIR", help="write the relations' figure into DIR (default: none)"
    )
    p.set_defaults(func=_cmd_commission)


def _cmd_commission(args: argparse.Namespace) -> int:
    from rollcan.offline.commission.command import run
    from rollcan.vehicle import ConfigError

    output = output_file(args.output) if args.output else None
    plot_dir = output_dir(args.plot) if args.plot else None
    try:
        status, text = run(args.log, args.config, output, args.json, plot_dir)
    except (ConfigError, FileNotFoundError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(text)
    return status


_SUBCOMMANDS.append(_add_commission)


def _add_vehicle_from_spec(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "vehicle-from-spec",
        help="derive a vehicle file from a data sheet (masses, springs, dampers, tyres)",
    )
    p.add_argument("spec", metavar="SPEC", help="data-sheet TOML ([spec] table)")
    p.add_argument(
        "-o", "--output", metavar="FILE", help="write the vehicle TOML here (default: stdout)"
    )
    p.set_defaults(func=_cmd_vehicle_from_spec)


def _cmd_vehicle_from_spec(args: argparse.Namespace) -> int:
    from rollcan.spec_sheet import load_spec, vehicle_from_spec
    from rollcan.vehicle import ConfigError, vehicle_to_toml

    try:
        vehicle = vehicle_from_spec(load_spec(args.spec))
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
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


_SUBCOMMANDS.append(_add_vehicle_from_spec)


# --- demo: the main job on the embedded default -----------------------------------------


def _add_demo(subparsers: argparse._SubParsersAction) -> None:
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
    p.set_defaults(func=_cmd_demo)


def _cmd_demo(args: argparse.Namespace) -> int:
    from rollcan.offline.demo import run_demo
    from rollcan.sim.scenarios import SCENARIOS

    if args.scenario not in SCENARIOS:
        raise UsageError(
            f"--scenario {args.scenario!r}: no such scenario; known: {', '.join(SCENARIOS)}"
        )
    run_demo(output_dir(args.output), args.scenario, vehicle=args.vehicle)
    return 0


_SUBCOMMANDS.append(_add_demo)


# --- deployment: systemd-install ---------------------------------------------------------


def _add_systemd_install(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "systemd-install",
        help="write rollcan.service, the networkd files and /etc/rollcan/rollcan.toml",
    )
    p.add_argument("--root", metavar="DIR", default="/", help="install under DIR (default /)")
    p.add_argument("--vcan", action="store_true", help="a bench on vcan0 instead of can0")
    p.add_argument("--force", action="store_true", help="replace an existing config/network")
    p.set_defaults(func=_cmd_systemd_install)


def _cmd_systemd_install(args: argparse.Namespace) -> int:
    from rollcan.gateway.systemd_files import install, report, rollcan_command

    command = rollcan_command()
    try:
        done = install(args.root, vcan=args.vcan, force=args.force, command=command)
    except OSError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print(report(done, args.root, command))
    return 0


_SUBCOMMANDS.append(_add_systemd_install)


# --- observability: status ---------------------------------------------------------------


def _add_status(subparsers: argparse._SubParsersAction) -> None:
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
    p.set_defaults(func=_cmd_status)


def _cmd_status(args: argparse.Namespace) -> int:
    """0: running and current; 3: stopped, not written lately, written in the future, or
    its pid gone; 1: no readable stats file (missing, not a regular file, malformed)."""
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
        print(
            f"error: no stats file {' or '.join(map(str, looked))}: is rollcan running? (a "
            "config's stats_file names another: `rollcan status FILE`)",
            file=sys.stderr,
        )
        return 1
    except (UnsafeFile, ValueError) as exc:  # the message names the file and what is wrong
        print(f"error: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:
        print(f"error: {path}: cannot read it: {exc.strerror or exc}", file=sys.stderr)
        return 1
    print(json.dumps(stats, indent=1) if args.json else f"{format_status(stats)}\nfile      {path}")
    return 0 if is_current(stats) else 3


_SUBCOMMANDS.append(_add_status)


def _add_monitor(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "monitor", help="live view of rollcan's output frames on a bus (roll, warning, faults)"
    )
    p.add_argument(
        "--config",
        metavar="FILE",
        help="gateway TOML: its [bus] and [output] (default: built-in defaults, the bus of "
        "`rollcan run` without a config)",
    )
    _add_bus_overrides(p)
    p.add_argument(
        "--duration",
        type=_positive,
        metavar="S",
        help="stop after S seconds (default: when interrupted; 10 with --once)",
    )
    p.add_argument("--once", action="store_true", help="print one view once both frames came")
    p.add_argument(
        "--refresh",
        type=_positive,
        metavar="S",
        help="s between redraws or lines (default: 0.2 on a terminal, else 1)",
    )
    p.set_defaults(func=_cmd_monitor)


def _cmd_monitor(args: argparse.Namespace) -> int:
    import can

    from rollcan.gateway.config import load_config, with_bus
    from rollcan.gateway.monitor import run_monitor
    from rollcan.vehicle import ConfigError

    try:
        config = with_bus(
            load_config(args.config),
            interface=args.interface,
            channel=args.channel,
            bitrate=args.bitrate,
        )
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    duration = args.duration
    if args.once and duration is None:
        duration = 10.0  # s: --once gives up when rollcan is not on the bus
    try:
        return run_monitor(
            config, sys.stdout, duration=duration, once=args.once, refresh=args.refresh
        )
    except (can.CanError, OSError, ValueError) as exc:
        print(
            f"error: cannot open {config.bus.interface} {config.bus.channel}: {exc}",
            file=sys.stderr,
        )
        return 1


_SUBCOMMANDS.append(_add_monitor)


_EXTRAS = {"vehiclemodels": "sim", "matplotlib": "plots"}
"""Top-level module of an optional dependency -> the extra that installs it."""


def log_level(command: str, verbose: int, quiet: int) -> int:
    """The logging level for `-v` (info), `-vv` (debug) and `-q` (one level quieter).

    The daemon logs info without -v: its log (journald) is what its operator reads, and
    its health lines are info. Every other command prints its results and logs warnings.
    """
    if verbose:
        return logging.DEBUG if verbose >= 2 else logging.INFO
    base = logging.INFO if command == "run" else logging.WARNING
    return min(base + 10 * quiet, logging.ERROR)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the `rollcan` console script; returns the exit status."""
    args = build_parser().parse_args(argv)
    logging.basicConfig(
        level=log_level(args.command, args.verbose, args.quiet),
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
        stream=sys.stderr,
    )
    try:
        status = int(args.func(args) or 0)
        sys.stdout.flush()  # here, where a closed pipe is caught, not at interpreter exit
        return status
    except BrokenPipeError:
        # The reader went away (`rollcan check-config | head`): stop quietly, and keep
        # Python from failing again on flushing stdout at exit.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141  # as a shell reports a command ended by SIGPIPE
    except UsageError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except ModuleNotFoundError as exc:
        extra = _EXTRAS.get((exc.name or "").partition(".")[0])
        if extra is None:
            return _internal_error(args.command, exc)
        print(
            f"error: rollcan {args.command} needs the {extra!r} extra: "
            f'pip install "rollcan[{extra}]"',
            file=sys.stderr,
        )
        return 2
    except (OSError, ValueError) as exc:  # a file that cannot be written, a bad input file
        logging.getLogger("rollcan").debug("rollcan %s failed", args.command, exc_info=True)
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:  # a bug: said in one line (the daemon logs its traceback)
        return _internal_error(args.command, exc)


def _internal_error(command: str, exc: BaseException) -> int:
    """Exit status 1 for an unexpected exception: one line, the traceback in the debug log
    (`-v`), or in the log at once for the daemon, whose log is what an operator reads."""
    logger = logging.getLogger("rollcan")
    if command == "run":
        logger.error("rollcan run failed", exc_info=exc)
    else:
        logger.debug("rollcan %s failed", command, exc_info=exc)
    print(
        f"error: internal error in rollcan {command}: {type(exc).__name__}: {exc} "
        "(rollcan -vv shows the traceback)",
        file=sys.stderr,
    )
    return 1
