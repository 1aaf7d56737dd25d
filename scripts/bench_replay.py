"""Section 3: `rollcan replay` end to end on the one-hour log vs the bare-library baseline.

rollcan: rollcan.offline.replay.replay(log, out_dir, config, progress=None) on its default
path, the columnar one (the log read in numpy blocks, the mapped messages checked and
decoded as arrays), which runs the gateway step at 100 Hz and writes estimates.csv, the
output log and summary.json. Baseline: python-can's LogReader plus cantools'
decode_message of every frame (the bench DBC knows every ID), nothing else.

Both are timed per segment of log time (600 s by default), the baseline's segment right
after rollcan's (see `run`): the median and spread are over the segments, the total
over all.
"""

from __future__ import annotations

import shutil
import time
from pathlib import Path

import bench_log
import can
import numpy as np
from bench_common import Figure

from rollcan.gateway.candump import CandumpLog, read_candump
from rollcan.gateway.config import load_config
from rollcan.gateway.log_time import LogClock, gap_limit
from rollcan.gateway.step import Gateway, run_frames
from rollcan.offline.columnar import ColumnStore, run_blocks
from rollcan.offline.logfile import LogFile
from rollcan.offline.replay import replay


def _segments(log: Path, start: float, segment: float) -> list[tuple[Path, int]]:
    """The log cut at every `segment` seconds of log time after `start`, as files beside
    it (cached), each with its frame count."""
    parts: list[list] = []
    out = None
    bound = -float("inf")
    with log.open() as src:
        for line in src:
            if float(line[1 : line.index(")")]) >= bound:  # the next segment starts
                if out is not None:
                    out.close()
                path = log.with_name(f"{log.stem}-seg{len(parts)}-{segment:g}s.log")
                parts.append([path, 0])
                out = None if path.exists() else path.open("w")
                bound = start + len(parts) * segment
            parts[-1][1] += 1
            if out is not None:
                out.write(line)
    if out is not None:
        out.close()
    return [(path, n) for path, n in parts]


def run(cache_dir: Path, seconds: float = 3600.0, segment: float = 600.0) -> list[Figure]:
    """Replay and baseline figures on the cached log of `seconds` of bus.

    rollcan replays the whole log in one pass. Each time its steps pass a segment boundary
    (every `segment` s of log time), the clock stops, the baseline decodes that same
    segment (a file of its lines), and the clock starts again: each pair of figures is
    measured within a minute of each other, so load that comes and goes on the machine
    hits both sides alike. Wall and process CPU time of each part are recorded.
    """
    t0 = 1.7e9
    started = time.perf_counter()
    log, traffic = bench_log.one_hour_log(cache_dir, seconds)
    made = time.perf_counter() - started
    _, db = bench_log.bench_database(cache_dir)
    n_frames = len(traffic)
    duration = float(traffic.t[-1] - traffic.t[0])
    first = t0 + float(traffic.t[0])
    segments = _segments(log, first, segment)
    decode = db.decode_message

    def baseline(path: Path) -> tuple[float, float]:
        """(wall, CPU) seconds of LogReader + cantools decode of every frame of `path`."""
        wall, cpu = time.perf_counter(), time.process_time()
        with can.LogReader(path) as reader:
            for msg in reader:
                decode(msg.arbitration_id, msg.data)
        return time.perf_counter() - wall, time.process_time() - cpu

    out_dir = cache_dir / "replay-out"
    shutil.rmtree(out_dir, ignore_errors=True)
    config = load_config(None)
    rc_times: list[tuple[float, float]] = []
    base_times: list[tuple[float, float]] = []
    mark = [time.perf_counter(), time.process_time()]
    next_bound = first + segment

    def close_segment() -> None:
        rc_times.append((time.perf_counter() - mark[0], time.process_time() - mark[1]))
        base_times.append(baseline(segments[len(base_times)][0]))
        mark[:] = [time.perf_counter(), time.process_time()]

    def on_step(result) -> None:
        nonlocal next_bound
        if result.now >= next_bound and len(rc_times) < len(segments) - 1:
            close_segment()
            next_bound += segment

    summary = replay(log, out_dir, config, progress=None, on_step=on_step)
    close_segment()
    counts = [n for _, n in segments]
    rates = [n / w for n, (w, _) in zip(counts, rc_times, strict=True)]
    base_rates = [n / w for n, (w, _) in zip(counts, base_times, strict=True)]
    wall, cpu = (sum(t[i] for t in rc_times) for i in (0, 1))
    base_wall, base_cpu = (sum(t[i] for t in base_times) for i in (0, 1))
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
    # CPU time is less moved by other load on the machine than wall time: the same two
    # passes, frames per second of this process's CPU.
    fig_cpu = Figure(
        "3 replay",
        "rollcan replay, frames per CPU second",
        "frames/s",
        [n_frames / cpu],
        note="whole pass, process CPU time",
    )
    fig_cpu.extra["peer"] = n_frames / base_cpu
    fig_base_cpu = Figure(
        "3 replay",
        "baseline, frames per CPU second",
        "frames/s",
        [n_frames / base_cpu],
        note="whole pass, process CPU time",
    )
    figs = [fig_rc, fig_base, fig_rt, fig_base_rt, fig_cpu, fig_base_cpu]
    return [*figs, *parts, fig_make]


def _head(log: Path, start: float, seconds: float) -> Path:
    """The log's lines up to `start + seconds` (s), as a file beside it (cached)."""
    head = log.with_name(f"{log.stem}-head{seconds:g}s.log")
    if not head.exists():
        with log.open() as src, head.open("w") as dst:
            for line in src:
                if float(line[1 : line.index(")")]) > start + seconds:
                    break
                dst.write(line)
    return head


def _breakdown(log: Path, config, start: float, seconds: float, db) -> list[Figure]:
    """Where replay's time goes, on the log's first `seconds` (one pass each, frames/s):
    reading alone (python-can's LogReader; rollcan's reader building every frame; rollcan's
    reader building the mapped IDs only, as the per-frame replay reads; the columnar
    replay's numpy blocks), reading and decoding everything (the baseline's work), and
    each replay path's reading plus the gateway's steps (run_frames, run_blocks; no files
    written)."""
    head = _head(log, start, seconds)
    only = Gateway(config).mapped_ids()

    def read() -> int:
        with can.LogReader(head) as reader:
            return sum(1 for _ in reader)

    def decode_all() -> int:
        n = 0
        decode = db.decode_message
        with can.LogReader(head) as reader:
            for msg in reader:
                decode(msg.arbitration_id, msg.data)
                n += 1
        return n

    def read_all() -> int:
        return sum(1 for _ in read_candump(head))

    def read_mapped() -> int:
        log = CandumpLog(head, only)
        return sum(1 for _ in log) + log.skipped

    def gateway_steps() -> int:
        log = CandumpLog(head, only)
        gateway = Gateway(config)
        for _ in run_frames(gateway, log):
            pass
        return gateway.counts.received + log.skipped

    def read_blocks() -> int:
        with LogFile(head, only) as log:
            return sum(len(block) for block in log.blocks()) + log.skipped

    def columnar_steps() -> int:
        gateway = Gateway(config, store=ColumnStore)
        with LogFile(head, only) as log:
            clock = LogClock(
                config.period, gap_limit(m.timeout for m in config.inputs), log.position
            )
            for _ in run_blocks(gateway, log.blocks(), clock):
                pass
            return gateway.counts.received + log.skipped

    cases = [
        ("python-can LogReader alone", read),
        ("rollcan.gateway.candump reader alone, every frame built", read_all),
        ("rollcan.gateway.candump reader alone, mapped IDs built (per-frame replay)", read_mapped),
        ("rollcan columnar reader alone, numpy blocks (replay)", read_blocks),
        ("LogReader + cantools decode all (baseline's work)", decode_all),
        ("rollcan reader (mapped IDs) + Gateway run_frames, no files", gateway_steps),
        ("rollcan columnar reader + run_blocks, no files (replay)", columnar_steps),
    ]
    figs = []
    n_frames = None
    for name, fn in cases:
        start_wall = time.perf_counter()
        n = fn()
        wall = time.perf_counter() - start_wall
        n_frames = n_frames or n
        if n != n_frames:
            raise RuntimeError(f"{name}: {n} frames, {n_frames} in the first case")
        figs.append(
            Figure(
                "3 replay",
                name,
                "frames/s",
                [n_frames / wall],
                note=f"first {seconds:g} s of the log, {n_frames:,} frames",
            )
        )
        if name.startswith(("rollcan.gateway.candump", "rollcan columnar reader alone")):
            figs[-1].note += ", ratio vs python-can's LogReader"
            figs[-1].extra["peer"] = figs[0].median
    return figs
