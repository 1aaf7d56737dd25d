"""`rollcan replay`: a recorded CAN log through the gateway's own step, on log time.

The step is `rollcan.gateway.step.run_frames` over the log's frames
(rollcan.offline.logfile: python-can's readers, or for candump -L .log files
rollcan.gateway.candump's reader of the same messages, which builds only the mapped IDs'
and counts the rest as the gateway would), the very code the daemon runs
(docs/design.md, "One path for live and replay"), on the log's time by the replay time rule
(rollcan.gateway.log_time, docs/replay.md). Writes, into DIR:
- estimates.csv: one row per loop step (ESTIMATE_COLUMNS; SI units, ISO 8855 axes);
  or the same as estimates.parquet or estimates.mcap (`replay`'s `estimates`);
- output.<format of the input>: the frames rollcan would have sent, stamped at their step;
- summary.json: frames read, decoded, ignored and rejected by reason, steps, the
  intervals during which each input was faulty, each warning level change with its time,
  what the time rule did ("time": every anomaly with its time and position) and what
  was read of the file ("log_file": damage with positions, bytes and lines lost).
A log that cannot be read at all, or holds no frame, raises LogError before anything is
written; so does an output that is one of the inputs (the log, a DBC, the state file).
Every output is written in a temporary folder in DIR and renamed into place when the
replay is complete (rollcan.files.Staged), summary.json last: a replay that fails or is
interrupted leaves the files DIR held before, and a DIR whose summary.json is there
holds the whole set.
"""

from __future__ import annotations

import contextlib
import csv
import itertools
import json
import operator
import os
import sys
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, NoReturn, TextIO

import can
from can.typechecking import Channel

from rollcan.estimation.signals import Input, States, WarningLevel
from rollcan.files import Staged, named_error, naming
from rollcan.gateway.adapted_state import StateFile
from rollcan.gateway.config import GatewayConfig, load_config
from rollcan.gateway.log_time import LogClock, gap_limit
from rollcan.gateway.step import Bank, Gateway, StepResult, adaptive, run_frames
from rollcan.offline.columnar import ColumnStore, run_blocks
from rollcan.offline.estimates_mcap import McapEstimates
from rollcan.offline.estimates_parquet import ParquetEstimates
from rollcan.offline.frame_blocks import FrameBlock
from rollcan.offline.log_span import last_stamp
from rollcan.offline.logfile import LogError, LogFile
from rollcan.progress import Progress, Stream

_FLOAT_COLUMNS = (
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
    "bank",
    "grade",
    "phi_abs",
)
"""The States floats estimates.csv holds, in its order: each is the States attribute of
the lower-cased name (E1_vy is States.e1_vy)."""

ESTIMATE_COLUMNS = (
    "t",
    *_FLOAT_COLUMNS,
    "warning_level",
    "wheel_lift",
    "phi_source",
    "vy_source",
    "faults",
)
"""Columns of estimates.csv: t in s (log time), angles rad, rates rad/s, speeds m/s; then
the warning level (0-3), wheel_lift (1: the inner wheels estimated off the ground), the
primary roll's and v_y's estimators by name, and the faulty inputs' bits."""

_STATE_FIELDS = tuple(column.lower() for column in _FLOAT_COLUMNS)

state_values = operator.attrgetter(*_STATE_FIELDS)
"""States -> its floats in the order of estimates.csv's float columns."""


def estimate_line(result: StepResult) -> str:
    """One estimates.csv line for a step, as csv.writer writes the row (CRLF ended).

    Floats go out as their repr (what csv writes for a float: no precision lost); no field
    needs quoting (numbers and estimator names). Joined by hand, not by csv.writer, whose
    per-field quoting checks cost as much as the formatting (tests/offline/test_replay.py
    compares the two).
    """
    s: States = result.states
    floats = ",".join(map(repr, map(float, state_values(s))))
    return (
        f"{float(result.now)!r},{floats},{int(s.warning_level)},{int(s.wheel_lift)},"
        f"{s.phi_source.name},{s.vy_source.name},{int(result.faults)}\r\n"
    )


@dataclass
class ReplaySummary:
    """What a replay saw; `as_dict()` is summary.json."""

    log: str
    frames_read: int = 0
    frames_written: int = 0
    frames_other_channel: int = 0
    """Frames of other channels than the one replayed (--channel)."""
    steps: int = 0
    first_t: float | None = None
    last_t: float | None = None
    counts: dict[str, Any] = field(default_factory=dict)
    fault_intervals: dict[str, list[list[float]]] = field(default_factory=dict)
    warnings: list[dict[str, Any]] = field(default_factory=list)
    wall_seconds: float = 0.0
    time: dict[str, Any] = field(default_factory=dict)
    """What the replay time rule did (rollcan.gateway.log_time.TimeReport)."""
    log_file: dict[str, Any] = field(default_factory=dict)
    roll_model: dict[str, Any] = field(default_factory=dict)
    """The roll model the estimators ended on (`roll_model_dict`)."""
    output_log: str = ""
    """The output log's name as written (.gz and all), beside summary.json."""
    estimates_file: str = ""
    """estimates.csv, estimates.parquet or estimates.mcap, beside summary.json."""
    """What was read of the file and what was lost (rollcan.offline.logfile.LogFile)."""

    @property
    def complete(self) -> bool:
        """True if the whole log file was read and nothing in it was lost."""
        return bool(self.log_file.get("complete", True))

    def as_dict(self) -> dict[str, Any]:
        first, last = self.first_t, self.last_t
        log_seconds = last - first if first is not None and last is not None else 0.0
        return {
            "log": self.log,
            "frames_read": self.frames_read,
            "frames_written": self.frames_written,
            "frames_other_channel": self.frames_other_channel,
            "steps": self.steps,
            "log_seconds": log_seconds,
            "wall_seconds": self.wall_seconds,
            "times_real_time": log_seconds / self.wall_seconds if self.wall_seconds else None,
            **self.counts,
            "fault_intervals": self.fault_intervals,
            "warnings": self.warnings,
            "time": self.time,
            "log_file": self.log_file,
            "roll_model": self.roll_model,
            "output_log": self.output_log,
            "estimates_file": self.estimates_file,
        }


_FAULT_BITS = tuple((int(flag), (flag.name or str(int(flag))).lower()) for flag in Input)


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


def _on_channel(
    frames: Iterable[can.Message], channel: str, summary: ReplaySummary, gateway: Gateway
) -> Iterator[can.Message]:
    """The frames of `channel`; the others counted (ignored by the gateway)."""
    for msg in frames:
        if str(msg.channel) == channel:
            yield msg
        else:
            summary.frames_other_channel += 1
            gateway.count_skipped(1)


def _counted(frames: Iterable[can.Message], summary: ReplaySummary) -> Iterator[can.Message]:
    for msg in frames:
        summary.frames_read += 1
        yield msg


def _counted_blocks(blocks: Iterable[FrameBlock], summary: ReplaySummary) -> Iterator[FrameBlock]:
    for block in blocks:
        summary.frames_read += len(block)
        yield block


def _report_progress(
    bar: Progress, summary: ReplaySummary, reader: LogFile, end: float | None
) -> None:
    """The replay's progress line: the log time stepped of the log's (`end`: its last
    stamp, where it is known), else how much of the file is read; frames, speed."""
    first, now = summary.first_t or 0.0, summary.last_t or 0.0
    log_s = now - first
    wall = max(time.monotonic() - bar.start, 1e-9)
    frames = summary.frames_read + reader.skipped
    bar.update(
        _fraction(first, now, end, reader),
        f"{log_s:,.1f} s of log, {frames:,d} frames, {log_s / wall:,.0f}x real time",
    )


def _fraction(first: float, now: float, end: float | None, reader: LogFile) -> float | None:
    """How far a run over a log is: by log time where the log's last stamp `end` is known,
    else by the bytes read (which run ahead of the steps by the reader's buffer)."""
    if end is not None and end > first:
        return (now - first) / (end - first)
    return reader.fraction_read()


def log_suffix(path: Path) -> str:
    """The log format's suffix, with .gz if compressed: 'drive.asc.gz' -> '.asc.gz'."""
    return "".join(path.suffixes[-2:]) if path.suffix.lower() == ".gz" else path.suffix


OUTPUT_FORMATS = ("log", "log.gz", "asc", "asc.gz", "blf", "csv", "csv.gz", "trc", "trc.gz")
"""What the output log may be written as (`output_format`): python-can's writers."""


def output_suffix(path: Path, output_format: str | None = None) -> str:
    """The output log's suffix: `output_format`'s, else the input's (python-can writes no
    .blf.gz or .mf4: those give .blf)."""
    if output_format is not None:
        if output_format not in OUTPUT_FORMATS:
            raise ValueError(f"output format {output_format!r}: one of {OUTPUT_FORMATS}")
        return "." + output_format
    suffix = log_suffix(path).lower()
    return suffix if suffix.lstrip(".") in OUTPUT_FORMATS else ".blf"


SUMMARY = "summary.json"


class OutputError(ValueError):
    """An output that cannot be written where asked (it is one of the inputs)."""


def _identity(path: Path) -> tuple[int, int] | None:
    try:
        st = os.stat(path)
    except OSError:
        return None
    return st.st_dev, st.st_ino


def refuse_inputs(outputs: Iterable[Path], inputs: Iterable[Path]) -> None:
    """OutputError if an output path is, or resolves to (a link, the same file by another
    name), one of the inputs: writing it would destroy the input."""
    by_id: dict[tuple[int, int], Path] = {}
    by_real: dict[str, Path] = {}
    for path in inputs:
        by_real[os.path.realpath(path)] = path
        key = _identity(path)
        if key is not None:
            by_id[key] = path
    for out in outputs:
        key = _identity(out)
        same = by_id.get(key) if key is not None else None
        same = same or by_real.get(os.path.realpath(out))
        if same is not None:
            raise OutputError(
                f"{out}: is the input {same}; writing it would destroy the input "
                "(give another output directory)"
            )


def output_names(log: Path, estimates: str = "csv", output_format: str | None = None) -> list[str]:
    """The names `replay` writes into its directory, in the order it renames them."""
    return [f"estimates.{estimates}", "output" + output_suffix(log, output_format), SUMMARY]


def _raise_named(exc: OSError, path: Path) -> NoReturn:
    """Raise `exc` with the file it was writing (a full disk or `ulimit -f` names none)."""
    named = named_error(exc, path)
    if named is exc:
        raise exc
    raise named from exc


def input_channel(log: Path, only: frozenset[tuple[int, bool]]) -> Channel | None:
    """The channel the log's first mapped frame came on (of its first frames; else the
    first frame's): the channel rollcan's outputs are written on."""
    with LogFile(log, only=only) as reader:
        first: can.Message | None = None
        for msg in itertools.islice(reader, 1000):
            if (msg.arbitration_id, bool(msg.is_extended_id)) in only:
                return msg.channel
            first = first or msg
        return first.channel if first is not None else None


def steps(
    log: str | Path,
    config: GatewayConfig | None = None,
    gateway: Gateway | None = None,
    progress: Stream = None,
    label: str = "replay",
) -> Iterator[StepResult]:
    """The gateway's steps over a log file, on log time (no files written); `gateway` to
    step one the caller holds (default: a new one for `config`). `progress`: where to
    report how much of the file is read (rollcan.progress), with `label`."""
    gateway = gateway or Gateway(config or load_config(None))
    bar = Progress(label, progress)
    with LogFile(Path(log), only=gateway.mapped_ids()) as reader:
        results = run_frames(gateway, reader, clock=_clock(gateway.config, reader))
        if not bar.enabled:
            yield from results
            return
        end = last_stamp(Path(log))
        first: float | None = None
        for k, result in enumerate(results):
            first = result.now if first is None else first
            if k % 100 == 0:
                fraction = _fraction(first, result.now, end, reader)
                bar.update(fraction, f"{result.now - first:,.1f} s of log")
            yield result
    bar.done()


def _clock(config: GatewayConfig, reader: LogFile) -> LogClock:
    return LogClock(config.period, gap_limit(m.timeout for m in config.inputs), reader.position)


def _no_frames(reader: LogFile) -> str:
    damage = reader.report()["damage"]
    why = f"; first problem at {damage[0]['position']}: {damage[0]['what']}" if damage else ""
    return f"{reader.path}: no CAN frames in it{why}"


def replay(
    log: str | Path,
    out_dir: str | Path,
    config: GatewayConfig | None = None,
    progress: TextIO | Literal["stderr"] | None = "stderr",
    on_step: Callable[[StepResult], None] | None = None,
    channel: str | None = None,
    state_file: str | Path | None = None,
    columnar: bool | None = None,
    estimates: Literal["csv", "parquet", "mcap"] = "csv",
    output_format: str | None = None,
) -> ReplaySummary:
    """Replay `log` (rollcan.offline.logfile.FORMATS, .gz too) into `out_dir`.

    `channel`: replay only the frames of that channel of a multi-channel log (the others
    are counted as ignored and in `frames_other_channel`) and write the outputs on it.
    `state_file`: what the estimators learnt of the car (rollcan.gateway.adapted_state),
    loaded first if it is there and saved after, so a recorded drive can warm it up.
    `columnar`: the frames in numpy blocks (rollcan.offline.columnar: the same steps, the
    same files) or one by one through run_frames; None: columnar unless `channel`.
    `estimates`: estimates.csv, or estimates.parquet (rollcan.offline.estimates_parquet:
    the same values, no decimal text; needs pyarrow), or estimates.mcap
    (rollcan.offline.estimates_mcap: the same values, the inputs, the warning and the
    faults, for Foxglove and PlotJuggler; needs mcap).
    `output_format`: the output log's (OUTPUT_FORMATS; default the input's). Its frames are
    rollcan's as sent (Tx) on the input's channel (`channel` if given, else the channel of
    the log's mapped frames).

    LogError if the log cannot be read at all or holds no frame (nothing written then).
    """
    log, out_dir = Path(log), Path(out_dir)
    config = config or load_config(None)
    if columnar is None:
        columnar = channel is None
    if columnar and channel is not None:
        raise ValueError("the columnar replay reads every channel: give no channel")
    gateway = Gateway(config, store=ColumnStore) if columnar else Gateway(config)
    summary = ReplaySummary(log=str(log))
    state = None
    learning = adaptive(gateway.bank)
    if state_file is not None and config.estimator.adapt and learning is not None:
        state = StateFile(Path(state_file), config.vehicle)
        state.load_into(learning.restore_adaptation)
    # sys.stderr as it is now, not as it was at import (a test's capture may have ended).
    bar = Progress("replay", sys.stderr if progress == "stderr" else progress)
    started = time.perf_counter()
    estimates_name, output_name, summary_name = output_names(log, estimates, output_format)
    output_path = out_dir / output_name
    summary.output_log = output_path.name
    summary.estimates_file = estimates_name
    inputs = [log, config.dbc, config.output.dbc]
    if state_file is not None:
        inputs.append(Path(state_file))
    refuse_inputs((out_dir / n for n in (estimates_name, output_name, summary_name)), inputs)
    with LogFile(log, only=gateway.mapped_ids()) as reader, Staged() as staged:
        # FrameBlocks on the columnar path, can.Messages on the per-frame one.
        frames: Iterator[Any] = reader.blocks() if columnar else iter(reader)
        first = next(frames, None)  # a log without a frame is refused before any output
        if first is None:
            raise LogError(_no_frames(reader))
        clock = _clock(config, reader)
        out_channel = channel if channel is not None else input_channel(log, gateway.mapped_ids())
        out_dir.mkdir(parents=True, exist_ok=True)
        estimates_path = out_dir / estimates_name
        with (
            naming(output_path),
            can.Logger(staged.path(output_path)) as writer,
            naming(estimates_path),
            _estimates(staged.path(estimates_path), estimates) as rows,
        ):
            if isinstance(writer, can.TRCWriter):  # its header names the file: the final one
                writer.filepath = os.path.abspath(output_path)
            outputs = _Outputs(summary, writer, rows, bar, on_step, reader, out_channel)
            outputs.paths = (estimates_path, output_path)
            outputs.end = last_stamp(log) if bar.enabled else None
            if columnar:
                blocks = _counted_blocks(itertools.chain([first], frames), summary)
                results = run_blocks(gateway, blocks, clock)
            else:
                frames = _counted(itertools.chain([first], frames), summary)
                if channel is not None:
                    frames = _on_channel(frames, channel, summary, gateway)
                results = run_frames(gateway, frames, clock=clock)
            for result in results:
                outputs.write(result)
        # Frames the reader counted without building them: unmapped, so ignored.
        skipped = reader.skipped
        summary.frames_read += skipped
        gateway.count_skipped(skipped)
        summary.log_file = reader.report()
        bar.done()
        summary.wall_seconds = time.perf_counter() - started
        summary.fault_intervals = outputs.faults.close(summary.last_t or 0.0)
        summary.counts = _counts_dict(gateway)
        summary.time = clock.report.as_dict()
        summary.roll_model = roll_model_dict(gateway.bank, state is not None and state.loaded)
        if state is not None and learning is not None:
            summary.roll_model["state_saved"] = state.save(learning.adaptation_state())
        summary_path = out_dir / summary_name
        with naming(summary_path):
            staged.path(summary_path).write_text(json.dumps(summary.as_dict(), indent=2) + "\n")
        # The old summary.json goes first: while the files are renamed, DIR holds no
        # summary.json beside a mixed set; the new one comes last.
        staged.commit(first_removed=[summary_path])
    return summary


def roll_model_dict(bank: Bank, state_loaded: bool = False) -> dict[str, Any]:
    """Which roll model the bank ended on: K (rad per m/s^2), w_n (rad/s), zeta, and which
    of them are adapted (summary.json's "roll_model"; {} for a bank that learns nothing)."""
    learning = adaptive(bank)
    if learning is None:
        return {}
    return {**learning.roll_choice.summary(), "state_loaded": state_loaded}


class _CsvEstimates:
    """estimates.csv, a line a step (`estimate_line`)."""

    def __init__(self, path: Path) -> None:
        self.file = path.open("w", newline="")  # atomic: a staged path (`replay`)
        csv.writer(self.file).writerow(ESTIMATE_COLUMNS)
        self._write = self.file.write

    def write(self, result: StepResult) -> None:
        self._write(estimate_line(result))

    def close(self) -> None:
        self.file.close()


_Rows = _CsvEstimates | ParquetEstimates | McapEstimates
ESTIMATE_FORMATS = ("csv", "parquet", "mcap")
"""What `--estimates` may be: estimates.csv, estimates.parquet, estimates.mcap."""


@contextlib.contextmanager
def _estimates(path: Path, kind: str) -> Iterator[_Rows]:
    """The estimates writer of `kind` on `path`."""
    if kind == "csv":
        rows: _Rows = _CsvEstimates(path)
    elif kind == "parquet":
        rows = ParquetEstimates(path, ESTIMATE_COLUMNS, state_values)
    elif kind == "mcap":
        rows = McapEstimates(path, ESTIMATE_COLUMNS, state_values)
    else:
        raise ValueError(f"estimates: {kind!r}; one of {ESTIMATE_FORMATS}")
    try:
        yield rows
    finally:
        rows.close()


class _Outputs:
    """Writes each step's estimates line and frames; tracks faults, warnings, progress."""

    def __init__(
        self,
        summary: ReplaySummary,
        writer: can.Listener,
        rows: _Rows,
        bar: Progress,
        on_step: Callable[[StepResult], None] | None,
        reader: LogFile,
        channel: Channel | None = None,
    ) -> None:
        self.summary, self.writer, self.bar, self.on_step = summary, writer, bar, on_step
        self.reader = reader
        self.channel = channel
        self.faults = _FaultTracker()
        self.level = WarningLevel.NONE
        self.end: float | None = None
        """The log's last stamp, s (where it is known): the progress's total."""
        self.write_row = rows.write
        self.paths = (Path("estimates"), Path("output"))
        """The estimates' and the output log's final paths, for a write error's message."""

    def write(self, result: StepResult) -> None:
        summary = self.summary
        if summary.first_t is None:
            summary.first_t = result.now
        summary.last_t = result.now
        summary.steps += 1
        try:
            self.write_row(result)
        except OSError as exc:
            _raise_named(exc, self.paths[0])
        try:
            for frame in result.frames:  # as rollcan sends them, on the input's channel
                frame.channel = self.channel
                frame.is_rx = False
                self.writer.on_message_received(frame)
        except OSError as exc:
            _raise_named(exc, self.paths[1])
        summary.frames_written += len(result.frames)
        self.faults.update(result.faults, result.now)
        if result.states.warning_level != self.level:
            self.level = result.states.warning_level
            summary.warnings.append({"t": result.now, "level": self.level.name})
        if self.on_step is not None:
            self.on_step(result)
        if self.bar.enabled and summary.steps % 100 == 0:
            _report_progress(self.bar, summary, self.reader, self.end)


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
        "counter_jumps": dict(sorted(c.counter_jumps.items())),
        "ignored_mux": dict(sorted(c.ignored_mux.items())),
        "went_stale": dict(sorted(c.went_stale.items())),
        "estimator_restarts": c.estimator_restarts,
        "output_clipped": dict(sorted(c.clipped.items())),
        "output_not_finite": dict(sorted(c.not_finite_out.items())),
    }
