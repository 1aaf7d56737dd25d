"""Section 3: `rollcan replay` end to end on the one-hour log vs the bare-library baseline.

rollcan: rollcan.offline.replay.replay(log, out_dir, config, progress=None), which reads
with python-can's LogReader, runs the gateway step at 100 Hz and writes estimates.csv, the
output log and summary.json. Baseline: python-can's LogReader plus cantools'
decode_message of every frame (the bench DBC knows every ID), nothing else.

One pass over an hour is long, so each pass is timed per segment of log time (600 s by
default): the median and spread are over the segments of one pass, the total over all.
"""

from __future__ import annotations

import itertools
import shutil
import time
from pathlib import Path

import bench_log
import can
import numpy as np
from bench_common import Figure

from rollcan.gateway.config import load_config
from rollcan.gateway.gateway import Gateway, run_frames
from rollcan.offline.replay import replay


def _segment_rates(marks: list[tuple[float, float]], traffic, t0: float) -> list[float]:
    """frames/s of each segment between successive (log time, wall time) marks."""
    rates = []
    for (t_a, w_a), (t_b, w_b) in itertools.pairwise(marks):
        n = np.searchsorted(traffic.t + t0, t_b) - np.searchsorted(traffic.t + t0, t_a)
        rates.append(float(n) / (w_b - w_a))
    return rates


def run(cache_dir: Path, seconds: float = 3600.0, segment: float = 600.0) -> list[Figure]:
    """Replay and baseline figures on the cached log of `seconds` of bus."""
    t0 = 1.7e9
    started = time.perf_counter()
    log, traffic = bench_log.one_hour_log(cache_dir, seconds)
    made = time.perf_counter() - started
    _, db = bench_log.bench_database(cache_dir)
    n_frames = len(traffic)
    duration = float(traffic.t[-1] - traffic.t[0])

    # Baseline: read + decode everything; a mark at each segment boundary of log time.
    marks = [(t0 + float(traffic.t[0]), time.perf_counter())]
    next_mark = marks[0][0] + segment
    decode = db.decode_message
    start = time.perf_counter()
    with can.LogReader(log) as reader:
        for msg in reader:
            if msg.timestamp >= next_mark:
                marks.append((next_mark, time.perf_counter()))
                next_mark += segment
            decode(msg.arbitration_id, msg.data)
    base_wall = time.perf_counter() - start
    marks.append((t0 + float(traffic.t[-1]) + 1e-6, time.perf_counter()))
    base_rates = _segment_rates(marks, traffic, t0)

    # rollcan replay, the whole command's library call; marks from the step times.
    out_dir = cache_dir / "replay-out"
    shutil.rmtree(out_dir, ignore_errors=True)
    config = load_config(None)
    start = time.perf_counter()
    marks = [(t0 + float(traffic.t[0]), start)]
    next_mark = marks[0][0] + segment

    def on_step(result) -> None:
        nonlocal next_mark
        if result.now >= next_mark:
            marks.append((next_mark, time.perf_counter()))
            next_mark += segment

    summary = replay(log, out_dir, config, progress=None, on_step=on_step)
    wall = time.perf_counter() - start
    marks.append((t0 + float(traffic.t[-1]) + 1e-6, time.perf_counter()))
    rates = _segment_rates(marks, traffic, t0)
    mapped = int(traffic.mapped.sum())
    decoded = summary.counts.get("frames_decoded", 0)
    rejected = sum(summary.counts.get("frames_rejected", {}).values())
    if summary.frames_read != n_frames or decoded != mapped or rejected:
        raise RuntimeError(
            f"replay read {summary.frames_read}/{n_frames} frames, decoded {decoded}/{mapped}, "
            f"rejected {rejected}"
        )
    note = (
        f"{n_frames:,} frames, {duration:,.0f} s of log ({n_frames / duration:,.0f} frames/s, "
        f"{mapped:,} mapped), {log.stat().st_size / 1e6:,.0f} MB; segments of {segment:g} s"
    )
    fig_rc = Figure("3 replay", "rollcan replay, frames/s", "frames/s", rates, note=note)
    fig_rc.extra["peer"] = float(np.median(base_rates))
    fig_rc.extra["total"] = n_frames / wall
    fig_base = Figure(
        "3 replay", "baseline LogReader + cantools decode all, frames/s", "frames/s", base_rates
    )
    fig_base.extra["total"] = n_frames / base_wall
    rate_per_s = n_frames / duration
    fig_rt = Figure(
        "3 replay",
        "rollcan replay, x real time",
        "x",
        [r / rate_per_s for r in rates],
        note=f"whole pass: {wall:,.1f} s wall, {duration / wall:,.0f}x",
    )
    fig_rt.extra["total"] = duration / wall
    fig_base_rt = Figure(
        "3 replay",
        "baseline, x real time",
        "x",
        [r / rate_per_s for r in base_rates],
        note=f"whole pass: {base_wall:,.1f} s wall, {duration / base_wall:,.0f}x",
    )
    fig_base_rt.extra["total"] = duration / base_wall
    parts = _breakdown(log, config, t0 + float(traffic.t[0]), 300.0, db)
    fig_make = Figure(
        "3 replay", "log generation (cached after the first run)", "s", [made], note=str(log)
    )
    return [fig_rc, fig_base, fig_rt, fig_base_rt, *parts, fig_make]


def _breakdown(log: Path, config, start: float, seconds: float, db) -> list[Figure]:
    """Where replay's time goes, on the log's first `seconds`: reading alone, reading and
    decoding everything (the baseline's work), and reading plus the gateway's steps
    (run_frames, no files written). Each is one pass, frames/s."""

    def head():
        with can.LogReader(log) as reader:
            for msg in reader:
                if msg.timestamp > start + seconds:
                    return
                yield msg

    def read() -> int:
        return sum(1 for _ in head())

    def decode_all() -> int:
        n = 0
        decode = db.decode_message
        for msg in head():
            decode(msg.arbitration_id, msg.data)
            n += 1
        return n

    def gateway_steps() -> int:
        n = 0

        def counted():
            nonlocal n
            for msg in head():
                n += 1
                yield msg

        for _ in run_frames(Gateway(config), counted()):
            pass
        return n

    cases = [
        ("python-can LogReader alone", read),
        ("LogReader + cantools decode all (baseline's work)", decode_all),
        ("LogReader + Gateway run_frames, no files", gateway_steps),
    ]
    try:  # rollcan's own candump reader, where the tree has one
        from rollcan.gateway.candump import read_candump
    except ImportError:
        pass
    else:

        def read_fast() -> int:
            n = 0
            for msg in read_candump(log):
                if msg.timestamp > start + seconds:
                    break
                n += 1
            return n

        cases.insert(1, ("rollcan.gateway.candump reader alone", read_fast))
    figs = []
    for name, fn in cases:
        start_wall = time.perf_counter()
        n = fn()
        rate = n / (time.perf_counter() - start_wall)
        figs.append(
            Figure("3 replay", name, "frames/s", [rate], note=f"first {seconds:g} s of the log")
        )
        if name.startswith("rollcan.gateway.candump"):
            figs[-1].note += ", ratio vs python-can's LogReader"
            figs[-1].extra["peer"] = figs[0].median
    return figs
