#!/usr/bin/env python3
"""Sections 4 and 5: the live daemon at 100 Hz on python-can's virtual bus under input load.

One process (the virtual bus is in-process only) holds three parties on one channel:
- a player thread sending the bench bus's frames on their schedule (batches every 0.5 ms);
- the daemon, `rollcan.gateway.daemon.Daemon` with the default config: its loop thread
  (which also drains the bus before each step) plus its link thread (opens the bus,
  then sleeps until a failure or stop);
- a listener thread receiving the ROLLCAN_STATE frames.
CPU is read per thread from /proc/self/task/<tid>/schedstat, so the daemon's share (loop
+ link thread; key "rx" in the JSON, the receive thread's name before the loop took over
reception) is reported apart from the player's and the listener's. The virtual bus
deep-copies each frame for every receiver in the *sender's* thread, so that cost lands on
the player (input) and on the daemon's loop (its three output frames a step). Unlike
SocketCAN, the virtual bus filters in software: the daemon's drain takes every frame off
its queue, mapped or not.

Run alone: .venv/bin/python scripts/bench_live.py --seconds 15 --scale 1.0 [--fifo 10]
(prints JSON)
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import threading
import time
from pathlib import Path

import can
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_log

from rollcan.gateway.config import load_config
from rollcan.gateway.daemon import Daemon, open_bus_config
from rollcan.gateway.notify import SystemdNotifier
from rollcan.gateway.schema import BusConfig
from rollcan.gateway.step import Gateway

STATE_ID = 0x3A0
TICK = os.sysconf("SC_CLK_TCK")


def thread_cpu(native_id: int) -> float:
    """CPU seconds of one thread of this process.

    From /proc/.../schedstat (the scheduler's nanosecond run time, as time.thread_time
    reads for the calling thread); /proc/.../stat's tick-sampled utime/stime would charge
    a thread that wakes on the timer tick a whole tick each time.
    """
    try:
        with open(f"/proc/self/task/{native_id}/schedstat") as f:
            return int(f.read().split()[0]) / 1e9
    except FileNotFoundError:
        with open(f"/proc/self/task/{native_id}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / TICK


class TimedGateway(Gateway):
    """The real Gateway, noting when mapped frames arrive and when steps start (time.time)."""

    def __init__(self, config, bank=None) -> None:
        super().__init__(config, bank)
        self.mapped_ids = {key[0] for key in self.decoder._decoders}
        self.arrivals: list[tuple[float, float]] = []  # (sent, handed to on_frame)
        self.step_starts: list[float] = []
        self.step_cpu: list[float] = []  # the loop thread's CPU time at each step start, s

    def on_frame(self, msg: can.Message, now: float) -> None:
        if msg.arbitration_id in self.mapped_ids:
            self.arrivals.append((msg.timestamp, time.time()))
        super().on_frame(msg, now)

    def step(self, now: float, dt: float | None = None):
        self.step_starts.append(time.time())
        self.step_cpu.append(time.thread_time())
        return super().step(now, dt)


def peak_rss_mb() -> float:
    """This process's peak resident set (VmHWM), MB.

    Not getrusage's ru_maxrss: Linux carries that over fork + exec, so a child started
    from a big parent reports the parent's peak.
    """
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    return float("nan")


def percentiles(values, scale: float = 1.0) -> dict[str, float]:
    a = np.asarray(values, dtype=float) * scale
    if a.size == 0:
        return {"p50": float("nan"), "p99": float("nan"), "max": float("nan")}
    return {"p50": float(np.median(a)), "p99": float(np.percentile(a, 99)), "max": float(a.max())}


def realtime(priority: int, native_id: int = 0) -> None:
    """SCHED_FIFO at `priority` for a thread (0: the calling one); no-op for priority 0."""
    if priority > 0:
        os.sched_setscheduler(native_id, os.SCHED_FIFO, os.sched_param(priority))


def run_live(seconds: float, scale: float, fifo: int = 0, channel: str = "rollcan-bench") -> dict:
    """Play `seconds` of bus (unrelated traffic x `scale`) into the daemon; the figures.

    fifo > 0 runs every thread (player, daemon's two, listener) under SCHED_FIFO at that
    priority: what a systemd unit's CPUSchedulingPolicy=fifo would give the daemon, with
    the bus simulation kept out of the other processes' way as a real bus would be.
    """
    cache = Path(__file__).resolve().parent.parent / "out" / "bench"
    _, db = bench_log.bench_database(cache)
    traffic = bench_log.make_traffic(db, seconds, rate_scale=scale, seed=11)
    config = dataclasses.replace(load_config(None), stats_file=None)  # not the user's
    rss_before = peak_rss_mb()

    def open_bus(_config, filters):
        # as the daemon opens its [bus]: a virtual bus gets no software filters, which
        # would end each drain at the first unmapped frame (open_bus_config)
        return open_bus_config(BusConfig(interface="virtual", channel=channel), filters)

    gateways: list[TimedGateway] = []

    def factory(cfg, bank):
        gw = TimedGateway(cfg, bank)
        gateways.append(gw)
        return gw

    daemon = Daemon(
        config, open_bus=open_bus, notifier=SystemdNotifier(None), gateway_factory=factory
    )
    listener_bus = can.Bus(interface="virtual", channel=channel)
    player_bus = can.Bus(interface="virtual", channel=channel)
    received: list[float] = []
    stop_listen = threading.Event()
    ids: dict[str, int] = {}
    cpu: dict[str, float] = {}

    def listen() -> None:
        ids["listener"] = threading.get_native_id()
        realtime(fifo)
        while not stop_listen.is_set():
            msg = listener_bus.recv(timeout=0.05)
            if msg is not None and msg.arbitration_id == STATE_ID:
                received.append(time.time())

    def run_daemon() -> None:
        ids["loop"] = threading.get_native_id()
        realtime(fifo)
        daemon.run()

    backlog = [0]
    stats = {"player_late_max": 0.0}

    def play() -> None:
        ids["player"] = threading.get_native_id()
        realtime(fifo)  # else it is preempted holding the GIL, and everyone waits for it
        cpu_start = time.thread_time()
        t = traffic.t - traffic.t[0]
        n = len(traffic)
        i = 0
        start = time.perf_counter()
        next_poll = 0.0
        send = player_bus.send
        while i < n:
            now = time.perf_counter() - start
            j = int(np.searchsorted(t, now, side="right"))
            if j > i:
                stats["player_late_max"] = max(stats["player_late_max"], now - float(t[i]))
            for k in range(i, j):
                dlc = int(traffic.dlc[k])
                send(
                    can.Message(
                        arbitration_id=int(traffic.frame_id[k]),
                        is_extended_id=bool(traffic.extended[k]),
                        dlc=dlc,
                        data=traffic.data[k, :dlc].tobytes(),
                    )
                )
            i = j
            if now >= next_poll and daemon.link is not None and daemon.link.bus is not None:
                backlog[0] = max(backlog[0], daemon.link.bus.queue.qsize())
                while player_bus.queue.qsize():  # the daemon's output reaches us too
                    player_bus.queue.get_nowait()
                next_poll = now + 0.1
            time.sleep(0.0005)
        player_cpu[0] = time.thread_time() - cpu_start

    player_cpu = [0.0]
    listener = threading.Thread(target=listen, name="listener", daemon=True)
    loop = threading.Thread(target=run_daemon, name="daemon-loop", daemon=True)
    listener.start()
    loop.start()
    if not daemon.running.wait(5.0) or not daemon.link.opened.wait(5.0):
        raise RuntimeError("daemon did not start")
    time.sleep(0.5)  # settle: discretisation caches, first steps
    rx = next(t for t in threading.enumerate() if t.name in ("rollcan-link", "rollcan-rx"))
    ids["rx"] = rx.native_id  # the link thread (named rollcan-rx when it also received)
    realtime(fifo, rx.native_id)
    player = threading.Thread(target=play, name="player", daemon=True)
    player.start()
    while "player" not in ids:
        time.sleep(0.001)
    ids.pop("player")  # gone before the end: it measures itself (time.thread_time)
    cpu0 = {name: thread_cpu(tid) for name, tid in ids.items()}
    proc0, wall0 = time.process_time(), time.perf_counter()
    wall0_epoch = time.time()
    n_received0 = len(received)
    player.join()
    # Let the daemon drain its queue before counting what it decoded.
    deadline = time.perf_counter() + 10.0
    while daemon.link.bus.queue.qsize() and time.perf_counter() < deadline:
        time.sleep(0.01)
    wall = time.perf_counter() - wall0
    cpu = {name: thread_cpu(tid) - cpu0[name] for name, tid in ids.items()}
    cpu["player"] = player_cpu[0]
    proc = time.process_time() - proc0
    time.sleep(0.2)
    n_received1 = len(received)
    daemon.stop()
    loop.join(5.0)
    stop_listen.set()
    listener.join(2.0)
    listener_bus.shutdown()
    player_bus.shutdown()
    gw = gateways[-1]
    counts = gw.counts
    rss_peak = peak_rss_mb()

    # Output period from the listener's receive times while the player ran.
    rx_times = np.asarray(received[n_received0:n_received1])
    intervals_ms = np.diff(rx_times) * 1e3
    jitter = percentiles(np.abs(intervals_ms - 1e3 * config.period))
    # Each state frame received -> the latest step start before it; a mapped frame's
    # arrival -> the first state frame received from a step that started after it.
    starts = np.asarray(gw.step_starts)
    outs = np.asarray(received)
    step_of = np.searchsorted(starts, outs, side="right") - 1
    ok = step_of >= 0
    out_lat = percentiles(outs[ok] - starts[step_of[ok]], 1e3)
    arr = np.asarray(gw.arrivals)
    rx_lat = percentiles(arr[:, 1] - arr[:, 0], 1e3)
    first_step = np.searchsorted(starts, arr[:, 1])  # first step starting after arrival
    ok = first_step < starts.size
    out_index = np.searchsorted(outs, starts[first_step[ok]])  # its frame, or a later one
    ok_out = out_index < outs.size
    in_out = percentiles(outs[out_index[ok_out]] - arr[ok, 0][ok_out], 1e3)

    # The loop thread's CPU per loop iteration (step start to step start: wake, drain, step,
    # send). The median iteration times the rate is what the loop costs when nothing
    # else takes the vCPU; the mean includes the iterations in which the hypervisor took
    # it while the thread was running (charged to the thread: no steal time here).
    in_window = (starts >= wall0_epoch) & (starts <= wall0_epoch + wall)
    per_iteration = np.diff(np.asarray(gw.step_cpu))[in_window[1:]]
    iteration_us = percentiles(per_iteration, 1e6)
    iteration_us["mean"] = float(np.mean(per_iteration) * 1e6) if per_iteration.size else np.nan

    sent_mapped = {}
    for name in bench_log.MAPPED_RATES:
        fid = db.get_message_by_name(name).frame_id
        sent_mapped[name] = int(np.sum(traffic.frame_id == fid))
    decoded = {k: int(v) for k, v in counts.decoded_by_message.items()}
    return {
        "seconds": seconds,
        "wall": wall,
        "frames_sent": len(traffic),
        "input_rate": len(traffic) / wall,
        "mapped_sent": sent_mapped,
        "mapped_decoded": decoded,
        "mapped_lost": sum(sent_mapped.values()) - sum(decoded.values()),
        "rejected": {str(k): int(v) for k, v in counts.rejected.items()},
        "received_by_daemon": counts.received,
        "overruns": counts.overruns,
        "drains_capped": getattr(daemon.link, "drains_capped", 0),
        "backlog_max": backlog[0],
        "player_late_max_ms": stats["player_late_max"] * 1e3,
        "period_ms": percentiles(intervals_ms),
        "jitter_ms": jitter,
        "step_to_output_ms": out_lat,
        "send_to_on_frame_ms": rx_lat,
        "input_to_output_ms": in_out,
        "cpu_share": {name: value / wall for name, value in cpu.items()},
        "daemon_cpu_share": (cpu["loop"] + cpu["rx"]) / wall,
        "loop_iteration_cpu_us": iteration_us,
        "loop_cpu_share_typical": iteration_us["p50"] * 1e-6 / config.period,
        "process_cpu_share": proc / wall,
        "rss_before_mb": rss_before,
        "rss_peak_mb": rss_peak,
    }


def run_bare(seconds: float, fifo: int = 0, period: float = 0.01) -> dict:
    """The floor: a bare loop on the daemon's deadlines (time.sleep, as the daemon waits),
    doing nothing else; then a busy loop that never sleeps.

    The bare loop's period jitter and CPU share are what this machine gives any Python
    thread that wakes at 100 Hz: the daemon cannot do better. The busy loop reads the clock
    back to back, so a gap between two reads is time its thread was not running although
    it never yielded: the hypervisor (or a higher-priority task) had the vCPU.
    """
    realtime(fifo)
    stamps = []
    cpu_stamps = []
    cpu0 = time.thread_time()
    t0 = time.monotonic()
    for k in range(1, int(seconds / period) + 1):
        delay = t0 + k * period - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        stamps.append(time.monotonic())
        cpu_stamps.append(time.thread_time())
    cpu = time.thread_time() - cpu0
    wall = time.monotonic() - t0
    intervals_ms = np.diff(stamps) * 1e3
    gaps = []
    clock = time.monotonic
    end = clock() + seconds / 4
    last = clock()
    while last < end:
        now = clock()
        if now - last > 0.5e-3:
            gaps.append(now - last)
        last = now
    gaps_ms = np.array(gaps) * 1e3
    return {
        "period_ms": percentiles(intervals_ms),
        "jitter_ms": percentiles(np.abs(intervals_ms - 1e3 * period)),
        "cpu_share": cpu / wall,
        "wake_cpu_us_p50": float(np.median(np.diff(cpu_stamps))) * 1e6,
        "busy_gaps_per_s": len(gaps) / (seconds / 4),
        "busy_gap_max_ms": float(gaps_ms.max()) if len(gaps) else 0.0,
        "busy_gaps_over_1ms_per_s": float((gaps_ms > 1.0).sum()) / (seconds / 4),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=15.0)
    parser.add_argument("--scale", type=float, default=1.0, help="unrelated traffic x this")
    parser.add_argument("--fifo", type=int, default=0, help="SCHED_FIFO priority, 0: none")
    parser.add_argument("--bare", action="store_true", help="only the bare timer loop")
    args = parser.parse_args()
    if args.bare:
        print(json.dumps(run_bare(args.seconds, args.fifo)))
    else:
        print(json.dumps(run_live(args.seconds, args.scale, args.fifo)))


if __name__ == "__main__":
    main()
