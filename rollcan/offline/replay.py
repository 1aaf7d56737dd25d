"""`rollcan replay`: a recorded CAN log through the gateway's own step, on log time.

The step is `rollcan.gateway.gateway.run_frames` over python-can's `LogReader` (or, for
candump -L .log files, rollcan.gateway.candump's reader of the same messages, which
builds only the mapped IDs' and counts the rest as the gateway would), the very code the
daemon runs (docs/design.md, "One path for live and replay"). Writes, into DIR:
- estimates.csv: one row per loop step (ESTIMATE_COLUMNS; SI units, ISO 8855 axes);
- output.<format of the input>: the frames rollcan would have sent, stamped at their step;
- summary.json: frames read, decoded, ignored and rejected by reason, steps, the
  intervals during which each input was faulty, and each warning level change with its time.
"""

from __future__ import annotations

import csv
import json
import operator
import sys
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import can

from rollcan.estimation.signals import Input, States, WarningLevel
from rollcan.gateway.candump import CandumpLog, open_log
from rollcan.gateway.config import GatewayConfig, load_config
from rollcan.gateway.gateway import Gateway, StepResult, run_frames

ESTIMATE_COLUMNS = (
    "t",
    "E1_vy",
    "E1_r",
    "E1_phi",
    "E1_p",
    "E2_phi",
    "E2_p",
    "E3_vy",
    "E3_r",
    "E3_phi",
    "E3_p",
    "E4_phi",
    "E4_p",
    "vy_old",
    "vy_new",
    "E5_phi",
    "E5_p",
    "E5_gyro_bias",
    "E5_accel_bias",
    "E6_vy",
    "vx",
    "phi",
    "p",
    "vy",
    "rollover_index",
    "ltr",
    "warning_level",
    "phi_source",
    "vy_source",
    "faults",
)
"""Columns of estimates.csv: t in s (log time), angles rad, rates rad/s, speeds m/s."""

_STATE_FIELDS = (
    "e1_vy",
    "e1_r",
    "e1_phi",
    "e1_p",
    "e2_phi",
    "e2_p",
    "e3_vy",
    "e3_r",
    "e3_phi",
    "e3_p",
    "e4_phi",
    "e4_p",
    "vy_old",
    "vy_new",
    "e5_phi",
    "e5_p",
    "e5_gyro_bias",
    "e5_accel_bias",
    "e6_vy",
    "vx",
    "phi",
    "p",
    "vy",
    "rollover_index",
    "ltr",
)


_state_values = operator.attrgetter(*_STATE_FIELDS)


def estimate_line(result: StepResult) -> str:
    """One estimates.csv line for a step, as csv.writer writes the row (CRLF ended).

    Floats go out as their repr (what csv writes for a float: no precision lost); no field
    needs quoting (numbers and estimator names). Joined by hand, not by csv.writer, whose
    per-field quoting checks cost as much as the formatting (tests/offline/test_replay.py
    compares the two).
    """
    s: States = result.states
    floats = ",".join(map(repr, map(float, _state_values(s))))
    return (
        f"{float(result.now)!r},{floats},{int(s.warning_level)},"
        f"{s.phi_source.name},{s.vy_source.name},{int(result.faults)}\r\n"
    )


@dataclass
class ReplaySummary:
    """What a replay saw; `as_dict()` is summary.json."""

    log: str
    frames_read: int = 0
    frames_written: int = 0
    steps: int = 0
    first_t: float | None = None
    last_t: float | None = None
    counts: dict[str, Any] = field(default_factory=dict)
    fault_intervals: dict[str, list[list[float]]] = field(default_factory=dict)
    warnings: list[dict[str, Any]] = field(default_factory=list)
    wall_seconds: float = 0.0

    def as_dict(self) -> dict[str, Any]:
        log_seconds = (self.last_t - self.first_t) if self.first_t is not None else 0.0
        return {
            "log": self.log,
            "frames_read": self.frames_read,
            "frames_written": self.frames_written,
            "steps": self.steps,
            "log_seconds": log_seconds,
            "wall_seconds": self.wall_seconds,
            "times_real_time": log_seconds / self.wall_seconds if self.wall_seconds else None,
            **self.counts,
            "fault_intervals": self.fault_intervals,
            "warnings": self.warnings,
        }


_FAULT_BITS = tuple((int(flag), flag.name.lower()) for flag in Input)


class _FaultTracker:
    """Turns per-step fault bits into [start, end] intervals per input, s of log time."""

    def __init__(self) -> None:
        self.open: dict[str, float] = {}
        self.intervals: dict[str, list[list[float]]] = {}

    def update(self, faults: Input, now: float) -> None:
        bits = int(faults)
        if not bits and not self.open:
            return  # the usual step: nothing faulty, nothing to close
        for bit, name in _FAULT_BITS:
            if bits & bit and name not in self.open:
                self.open[name] = now
            elif not bits & bit and name in self.open:
                self.intervals.setdefault(name, []).append([self.open.pop(name), now])

    def close(self, now: float) -> dict[str, list[list[float]]]:
        for name, start in self.open.items():
            self.intervals.setdefault(name, []).append([start, now])
        self.open.clear()
        return self.intervals


def _counted(frames: Iterable[can.Message], summary: ReplaySummary) -> Iterator[can.Message]:
    for msg in frames:
        summary.frames_read += 1
        if summary.first_t is None:
            summary.first_t = msg.timestamp
        summary.last_t = msg.timestamp
        yield msg


class _Progress:
    """A one-line progress report on stderr, only when stderr is a terminal."""

    def __init__(self, stream: TextIO, interval: float = 0.5) -> None:
        self.stream = stream
        self.enabled = stream.isatty()
        self.interval = interval
        self.start = self.last = time.monotonic()

    def update(self, summary: ReplaySummary, skipped: int) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        if now - self.last < self.interval:
            return
        self.last = now
        log_s = (summary.last_t or 0.0) - (summary.first_t or 0.0)
        wall = now - self.start
        frames = summary.frames_read + skipped
        self.stream.write(
            f"\rreplay: {log_s:9.1f} s of log, {frames:>10,d} frames, "
            f"{frames / wall:>9,.0f} frames/s, {log_s / wall:6.0f}x real time"
        )
        self.stream.flush()

    def done(self) -> None:
        if self.enabled:
            self.stream.write("\n")


def log_suffix(path: Path) -> str:
    """The log format's suffix, with .gz if compressed: 'drive.asc.gz' -> '.asc.gz'."""
    return "".join(path.suffixes[-2:]) if path.suffix == ".gz" else path.suffix


def steps(log: str | Path, config: GatewayConfig | None = None) -> Iterator[StepResult]:
    """The gateway's steps over a log file, on log time (no files written)."""
    gateway = Gateway(config or load_config(None))
    with open_log(Path(log), only=gateway.mapped_ids()) as reader:
        yield from run_frames(gateway, reader)


def _skipped(reader: object) -> int:
    """Frames a reader counted but did not build (CandumpLog with `only`), so far."""
    return reader.skipped if isinstance(reader, CandumpLog) else 0


def replay(
    log: str | Path,
    out_dir: str | Path,
    config: GatewayConfig | None = None,
    progress: TextIO | None = sys.stderr,
    on_step: Callable[[StepResult], None] | None = None,
) -> ReplaySummary:
    """Replay `log` (any format python-can's LogReader reads, .gz too) into `out_dir`."""
    log, out_dir = Path(log), Path(out_dir)
    if not log.is_file():
        raise FileNotFoundError(f"no such log file: {log}")
    config = config or load_config(None)
    out_dir.mkdir(parents=True, exist_ok=True)
    gateway = Gateway(config)
    summary = ReplaySummary(log=str(log))
    faults = _FaultTracker()
    level = WarningLevel.NONE
    bar = _Progress(progress) if progress is not None else None
    started = time.perf_counter()
    output_path = out_dir / ("output" + log_suffix(log))
    with (
        open_log(log, only=gateway.mapped_ids()) as reader,
        can.Logger(output_path) as writer,
        (out_dir / "estimates.csv").open("w", newline="") as csv_file,
    ):
        csv.writer(csv_file).writerow(ESTIMATE_COLUMNS)
        write_row = csv_file.write
        last_now = 0.0
        for result in run_frames(gateway, _counted(reader, summary)):
            summary.steps += 1
            write_row(estimate_line(result))
            for frame in result.frames:
                writer.on_message_received(frame)
            summary.frames_written += len(result.frames)
            faults.update(result.faults, result.now)
            if result.states.warning_level != level:
                level = result.states.warning_level
                summary.warnings.append({"t": result.now, "level": level.name})
            last_now = result.now
            if on_step is not None:
                on_step(result)
            if bar is not None and summary.steps % 100 == 0:
                bar.update(summary, _skipped(reader))
        # Frames the reader counted without building them: unmapped, so ignored.
        skipped = _skipped(reader)
        summary.frames_read += skipped
        gateway.count_skipped(skipped)
    if bar is not None:
        bar.done()
    summary.wall_seconds = time.perf_counter() - started
    summary.fault_intervals = faults.close(last_now)
    summary.counts = _counts_dict(gateway)
    (out_dir / "summary.json").write_text(json.dumps(summary.as_dict(), indent=2) + "\n")
    return summary


def _counts_dict(gateway: Gateway) -> dict[str, Any]:
    c = gateway.counts_snapshot()
    return {
        "frames_received": c.received,
        "frames_decoded": c.decoded,
        "frames_ignored": c.ignored,
        "error_frames": c.error_frames,
        "frames_rejected": {str(reason): n for reason, n in sorted(c.rejected.items())},
        "signals_rejected": {
            f"{name}:{reason}": n for (name, reason), n in sorted(c.signal_rejected.items())
        },
        "decoded_by_message": dict(sorted(c.decoded_by_message.items())),
        "went_stale": dict(sorted(c.went_stale.items())),
        "output_clipped": dict(sorted(c.clipped.items())),
    }
