"""`rollcan demo`: the whole product on one machine, no CAN hardware and no config.

1. The reference simulator writes a fishhook: a CAN log and its truth.
2. The daemon (`rollcan run`'s own Daemon) runs on python-can's virtual bus with the
   default configuration and the plant's vehicle file as a user would have it: calibrated
   by `rollcan calibrate` on a multisine drive (shipped with the package), or with
   `vehicle="nominal"` the data-sheet vehicle (the default vehicle).
3. A player sends the log onto that bus in real time; a listener decodes rollcan's frames
   and shows the roll angle and the warning level live.
4. At the end: the live outputs against truth, the offline replay of the same log
   (every estimator) against truth, and the path of the plot.
"""

from __future__ import annotations

import math
import os
import sys
import threading
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TextIO

import can
import numpy as np

from rollcan.estimation.config import EstimatorConfig
from rollcan.gateway.config import (
    GatewayConfig,
    decode_numbers,
    default_config,
    load_database,
    with_bus,
)
from rollcan.gateway.daemon import Daemon
from rollcan.gateway.notify import SystemdNotifier
from rollcan.offline.evaluate import DEFAULT_SKIP, evaluate, format_table, read_columns
from rollcan.offline.replay import replay
from rollcan.resources import package_data
from rollcan.vehicle import VehicleParams, load_vehicle

_LEVEL_NAMES = ("NONE", "CAUTION", "WARNING", "CRITICAL")
CALIBRATED_VEHICLE = "vehicles/vw-vanagon.calibrated.toml"
"""The demo plant's (CommonRoad vehicle 3) calibrated vehicle file, in package data."""
VEHICLE_CHOICES = ("calibrated", "nominal")


def demo_vehicle(choice: str) -> tuple[VehicleParams, str]:
    """The vehicle the demo runs with, and a line that says which it is."""
    if choice == "calibrated":
        path = package_data() / CALIBRATED_VEHICLE
        return load_vehicle(path), (
            f"vehicle: the VW Vanagon calibrated by rollcan calibrate on a multisine drive "
            f"({path}); --vehicle nominal for its data sheet alone"
        )
    if choice == "nominal":
        return VehicleParams(), (
            "vehicle: the VW Vanagon from its data sheet, uncalibrated (the default vehicle)"
        )
    raise ValueError(f"vehicle {choice!r}: must be one of {VEHICLE_CHOICES}")


@dataclass
class LiveSample:
    """One ROLLCAN_STATE/WARNING pair as the listener decoded it: t in s of log time (the
    state frame's send stamp against the player's start), the rollover index."""

    t: float
    roll_deg: float
    roll_rate_dps: float
    vy: float
    level: int
    index: float = 0.0


def play(bus: can.BusABC, log: Path, start: float, stop: threading.Event) -> None:
    """Send the frames of `log` onto `bus` in real time from `start` (python-can's
    MessageSync, no pause skipped), until `stop` is set. Real time only: the daemon steps
    on the wall clock, so a log played faster would give each step more than its dt of
    driving.

    `start` is a time.monotonic() value; the first frame goes out then.
    """
    frames = list(can.LogReader(log))
    if stop.wait(max(start - time.monotonic(), 0.0)):
        return
    for msg in can.MessageSync(frames, timestamps=True, skip=0):
        if stop.is_set():
            break
        bus.send(msg)


def _live_line(sample: LiveSample, width: int = 30) -> str:
    filled = min(width, int(abs(sample.roll_deg) / 10.0 * width))
    bar = "#" * filled + "." * (width - filled)
    return (
        f"t {sample.t:5.2f} s  roll {sample.roll_deg:+6.2f} deg [{bar}]  "
        f"warning {_LEVEL_NAMES[sample.level]:<8s}"
    )


def run_demo(
    out_dir: str | Path = "rollcan-demo",
    scenario: str = "fishhook",
    stream: TextIO | None = None,
    seed: int = 1,
    vehicle: str = "calibrated",
) -> dict[str, object]:
    """Run the demo; returns the figures it printed (for tests)."""
    from rollcan.sim.scenarios import generate  # the `sim` extra

    stream = stream or sys.stdout
    out = Path(out_dir)
    params, vehicle_line = demo_vehicle(vehicle)
    print(f"simulating {scenario} (CommonRoad multi-body VW Vanagon) ...", file=stream)
    files = generate(scenario, out, seed=seed, fmt="log")
    print(vehicle_line, file=stream)
    channel = f"rollcan-demo-{os.getpid()}"
    # No stats file: the user's default one is a `rollcan run`'s, which may be running.
    config: GatewayConfig = replace(
        with_bus(default_config(), interface="virtual", channel=channel),
        vehicle=params,
        stats_file=None,
    )
    daemon = Daemon(config, notifier=SystemdNotifier({}))
    daemon_thread = threading.Thread(target=daemon.run, name="rollcan-daemon", daemon=True)
    daemon_thread.start()
    if not daemon.running.wait(5.0):
        raise RuntimeError("the daemon did not start within 5 s")
    db = load_database(config.output.dbc)
    state_message = db.get_message_by_name(config.output.state_message)
    warning_message = db.get_message_by_name(config.output.warning_message)
    state_id, warning_id = state_message.frame_id, warning_message.frame_id
    listener = can.Bus(
        interface="virtual",
        channel=channel,
        can_filters=[{"can_id": i, "can_mask": 0x7FF} for i in (state_id, warning_id)],
    )
    player = can.Bus(interface="virtual", channel=channel)
    stop = threading.Event()
    print(
        f"playing {files.log} onto virtual bus {channel!r}, rollcan running at "
        f"{config.rate_hz:g} Hz:",
        file=stream,
    )
    t_play = time.monotonic() + 0.1
    # the virtual bus stamps a frame with time.time() when it is sent: the step's instant
    t_play_wall = time.time() + (t_play - time.monotonic())
    player_thread = threading.Thread(
        target=play, args=(player, files.log, t_play, stop), daemon=True
    )
    player_thread.start()
    samples: list[LiveSample] = []
    last_state: dict[str, float] | None = None
    state_stamp = 0.0
    tty = stream.isatty()
    last_print = 0.0
    tail_until: float | None = None
    try:
        while tail_until is None or time.monotonic() < tail_until:
            if tail_until is None and not player_thread.is_alive():
                tail_until = time.monotonic() + 0.2  # the steps after the last input frame
            msg = listener.recv(0.05)
            if msg is None:
                continue
            message = state_message if msg.arbitration_id == state_id else warning_message
            decoded = decode_numbers(message, msg.data)
            if msg.arbitration_id == state_id:
                last_state, state_stamp = decoded, msg.timestamp
                continue
            if last_state is None:
                continue
            sample = LiveSample(
                t=state_stamp - t_play_wall,
                roll_deg=float(last_state["RollAngle"]),
                roll_rate_dps=float(last_state["RollRate"]),
                vy=float(last_state["LatVelocity"]),
                level=int(decoded["WarningLevel"]),
                index=float(decoded["RolloverIndex"]),
            )
            samples.append(sample)
            now = time.monotonic()
            if now - last_print >= (0.05 if tty else 0.5):
                last_print = now
                print(
                    ("\r" if tty else "") + _live_line(sample),
                    end="" if tty else "\n",
                    file=stream,
                    flush=True,
                )
    finally:
        stop.set()
        daemon.stop()
        daemon_thread.join(5.0)
        listener.shutdown()
        player.shutdown()
    if tty:
        print(file=stream)
    counts = daemon.gateway.counts_snapshot() if daemon.gateway else None

    figures = _live_accuracy(samples, files.truth)
    print(
        f"\nlive, {len(samples)} output steps received: RMS error against truth (the first "
        f"{DEFAULT_SKIP:g} s left out) "
        f"roll {figures['roll_rms_deg']:.3f} deg, roll rate {figures['p_rms_dps']:.3f} deg/s, "
        f"v_y {figures['vy_rms']:.3f} m/s; highest warning {figures['max_level']}",
        file=stream,
    )
    if counts is not None:
        print(
            f"daemon: {counts.received} frames received, {counts.decoded} decoded, "
            f"{counts.total_rejected()} rejected, {counts.steps} steps, "
            f"{counts.overruns} overruns",
            file=stream,
        )
    replay_dir = out / "replay"
    replay(files.log, replay_dir, config, progress=None)
    result = evaluate(
        replay_dir / "estimates.csv", files.truth, skip=DEFAULT_SKIP, config=config.estimator
    )
    print("\noffline replay of the same log, every estimator against truth:\n", file=stream)
    print(format_table(result, scenario), file=stream)
    estimates = read_columns(replay_dir / "estimates.csv")
    offline_level = int(estimates["warning_level"].max())
    offline_peak = float(np.abs(estimates["rollover_index"]).max())
    print(
        "\n"
        + levels_line(
            max(s.level for s in samples),
            max(abs(s.index) for s in samples),
            offline_level,
            offline_peak,
            config.estimator,
        ),
        file=stream,
    )
    figures["offline_level"] = _LEVEL_NAMES[offline_level]
    try:
        from rollcan.offline.plots import plot_primary

        png = plot_primary(
            replay_dir / "estimates.csv",
            files.truth,
            out / f"{scenario}.png",
            f"{scenario}: rollcan's outputs against truth ({vehicle} vehicle)",
        )
        print(f"\nplot: {png}", file=stream)
        figures["plot"] = str(png)
    except ImportError:
        print(
            "\n(install the `plots` extra for the plot: pip install 'rollcan[plots]')", file=stream
        )
    figures["samples"] = len(samples)
    figures["evaluation"] = result
    return figures


def levels_line(
    live_level: int,
    live_peak: float,
    offline_level: int,
    offline_peak: float,
    config: EstimatorConfig,
) -> str:
    """The highest level live and offline, and where they differ, why: the peak rollover
    index of each against the threshold between the two levels."""
    live, offline = _LEVEL_NAMES[live_level], _LEVEL_NAMES[offline_level]
    if live_level == offline_level:
        return (
            f"highest level: {live} live and offline alike (peak rollover index live "
            f"{live_peak:.3f}, offline {offline_peak:.3f})"
        )
    thresholds = (config.ltr_caution, config.ltr_warning, config.ltr_critical)
    between = max(live_level, offline_level)
    threshold = thresholds[between - 1]
    return (
        f"highest level: {live} live, {offline} offline. The peak rollover index is at "
        f"{_LEVEL_NAMES[between]}'s threshold {threshold:g} in both (live {live_peak:.3f}, "
        f"offline {offline_peak:.3f}): a knife-edge. The daemon steps on its own clock, so "
        "its steps see the log at other instants than the replay's (and a late step skips "
        "some), and near a threshold that decides the level."
    )


def _live_accuracy(samples: list[LiveSample], truth_csv: Path) -> dict[str, object]:
    if not samples:
        raise RuntimeError("no rollcan frames were received on the virtual bus")
    truth = read_columns(truth_csv)
    t = np.array([s.t for s in samples])
    keep = (t >= truth["t"][0] + DEFAULT_SKIP) & (t <= truth["t"][-1])

    def rms(values: list[float], column: str, scale: float) -> float:
        ref = np.interp(t[keep], truth["t"], truth[column]) * scale
        return float(np.sqrt(np.mean((np.array(values)[keep] - ref) ** 2)))

    deg = 180.0 / math.pi
    return {
        "roll_rms_deg": rms([s.roll_deg for s in samples], "phi", deg),
        "p_rms_dps": rms([s.roll_rate_dps for s in samples], "p", deg),
        "vy_rms": rms([s.vy for s in samples], "vy", 1.0),
        "max_level": _LEVEL_NAMES[max(s.level for s in samples)],
    }
