"""Fleet replay: many logs, one `replay` each, on local worker processes or a Dask cluster.

    rollcan replay LOG... | DIR | @LIST -o OUT [--workers N | --scheduler tcp://HOST:8786]

Each log is replayed by `rollcan.offline.replay.replay` into OUT/<log name>/ by a worker
(`replay_one`, a plain function: a process of a local pool, or a Dask worker); what comes
back is a small `entry` (counts, anomalies, every warning episode) that the caller
gathers into OUT/fleet.json, OUT/fleet.parquet (one row per log), OUT/episodes.parquet
(one row per warning episode) and OUT/fleet.md (the closest calls first). Nothing here
changes what one replay computes.

Resumable: OUT/<name>/fleet-entry.json records the log's content hash, the config's (with
the options) and the size of every output; it is removed before any output of the log
is touched and written after all of them are in place, so a log whose entry matches is
done, and is not replayed again. A log that fails (unreadable, no frames, a worker lost)
is an entry with its reason; the others go on.

Nothing lost, nothing overwritten (docs/fleet.md, "Safe outputs"): one run per OUT
(rollcan.offline.out_lock), every file written under a temporary name and renamed into
place (rollcan.files), no output over an input, no name that leads out of OUT, and OUT
never scanned for logs.

Logs are paths the workers can see, or fsspec URLs (copied to a local temporary file on
the worker first); OUT must be a directory every worker can write. `dask_processes`
starts a scheduler and workers on 127.0.0.1, to try a cluster run on one machine.
"""

from __future__ import annotations

import asyncio
import codecs
import contextlib
import hashlib
import json
import math
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import zlib
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future, ProcessPoolExecutor, ThreadPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from rollcan import __version__
from rollcan.estimation.signals import WarningLevel
from rollcan.files import Staged, UnsafeFile, naming, read_regular, write_atomic
from rollcan.gateway.config import load_config
from rollcan.gateway.step import StepResult
from rollcan.offline.estimates_mcap import needs_mcap
from rollcan.offline.logfile import FORMATS, LogError, TolerantGzip
from rollcan.offline.out_lock import LockedError, out_lock
from rollcan.offline.replay import (
    SUMMARY,
    OutputError,
    log_suffix,
    output_names,
    refuse_inputs,
    replay,
)

ENTRY_FILE = "fleet-entry.json"
DONE_BEFORE = "done_before"
"""The key `on_entry`'s entries carry: True for a log an earlier run had done (its
fleet-entry.json matched the log's content and the config), which was not replayed."""
EXTRA = "pip install 'rollcan[fleet]'"
_HASH_CHUNK = 1 << 20


class FleetError(Exception):
    """A fleet replay that cannot start (a missing extra, no logs, a bad list)."""


def needs(module: str) -> Any:
    """Import `module` of the `fleet` extra, or FleetError naming the extra."""
    try:
        return __import__(module, fromlist=["_"])
    except ImportError:
        raise FleetError(
            f"replaying several logs needs the fleet extra ({module} is missing): {EXTRA}"
        ) from None


def _is_url(text: str) -> bool:
    return "://" in text


def _is_log(path: Path) -> bool:
    suffixes = [s.lower() for s in path.suffixes]
    if suffixes and suffixes[-1] == ".gz":
        suffixes = suffixes[:-1]
    return bool(suffixes) and suffixes[-1] in FORMATS


FLEET_FILES = ("fleet.json", "fleet.parquet", "episodes.parquet", "fleet.md")
"""What a fleet run writes into OUT itself: no log's name may be one of them."""

_CSV_HEADER = b"timestamp,arbitration_id"
"""How python-can's CSV logs begin (rollcan's estimates and truth CSVs begin with t,)."""


@dataclass
class FleetInputs:
    """The logs LOG, DIR and @LIST arguments name, and the files of DIRs left out."""

    logs: list[str] = field(default_factory=list)
    skipped: dict[str, int] = field(default_factory=dict)
    """Files of the DIRs not taken, by why: 'truth CSV', 'JSON sidecar', ..."""

    def skip(self, why: str) -> None:
        self.skipped[why] = self.skipped.get(why, 0) + 1


def _csv_is_can_log(path: Path) -> bool:
    """A .csv(.gz) that begins as python-can's CSV logs do (cheap: the first bytes)."""
    try:
        with path.open("rb") as raw:
            stream = TolerantGzip(raw) if path.suffix.lower() == ".gz" else raw
            head = stream.read(len(_CSV_HEADER))
    except (OSError, EOFError, zlib.error):
        return True  # unreadable: taken, and its replay says why it fails
    return head.lower() == _CSV_HEADER


def _why_not_a_log(path: Path) -> str | None:
    """None if a file found in a DIR is taken as a CAN log, else why not."""
    name = path.name.lower()
    if name.startswith("."):
        return "hidden file"
    if name.endswith((".truth.csv", ".truth.csv.gz")):
        return "truth CSV"
    if not _is_log(path):
        return "JSON sidecar" if name.endswith(".json") else "not a CAN log by its name"
    if name.endswith((".csv", ".csv.gz")) and not _csv_is_can_log(path):
        return "CSV that is not a CAN log"
    return None


def _inside(path: str, folder: str) -> bool:
    return path == folder or path.startswith(folder.rstrip(os.sep) + os.sep)


def _scan_dir(folder: Path, out: str | None, inputs: FleetInputs) -> None:
    """A DIR's logs, recursively, sorted; OUT (and hidden folders) never entered."""
    found: list[str] = []
    for root, dirs, files in os.walk(folder):
        kept = []
        for d in dirs:
            if out is not None and _inside(os.path.realpath(os.path.join(root, d)), out):
                inputs.skip("the output directory")
            elif d.startswith("."):
                inputs.skip("hidden folder")
            else:
                kept.append(d)
        dirs[:] = kept
        for f in files:
            path = Path(root, f)
            why = _why_not_a_log(path) if path.is_file() else "not a file"
            if why is None:
                found.append(str(path))
            else:
                inputs.skip(why)
    inputs.logs += sorted(found)


_LIST_LIMIT = 64 << 20
"""Bytes an @LIST may hold: a million paths of 60 characters."""


def _read_list(arg: str, inputs: FleetInputs) -> None:
    """@LIST: one path or URL a line (blank lines and # comments skipped); a relative path
    is relative to the list's folder."""
    if not arg[1:]:
        raise FleetError("@: give the list's file name after @ (@LIST)")
    listing = Path(arg[1:])
    try:
        text = read_regular(listing, _LIST_LIMIT)
    except FileNotFoundError:
        raise FleetError(f"{listing}: no such list of logs") from None
    except UnsafeFile as exc:  # a FIFO, a device, a directory, a huge file
        raise FleetError(f"{exc}: not a list of logs") from None
    except OSError as exc:
        raise FleetError(f"{listing}: cannot read the list: {exc.strerror or exc}") from None
    if text.startswith(codecs.BOM_UTF8):  # UTF-8 all the same (Windows editors write it)
        text = text[len(codecs.BOM_UTF8) :]
    for number, raw in enumerate(text.splitlines(), 1):
        try:
            line = raw.decode("utf-8").strip()
        except UnicodeDecodeError:
            raise FleetError(
                f"{listing}: line {number} is not UTF-8 text ({raw[:60]!r}); save the list as UTF-8"
            ) from None
        if not line or line.startswith("#"):
            continue
        if not _is_url(line) and not Path(line).is_absolute():
            line = str(listing.parent / line)
        inputs.logs.append(line)


def scan(args: Iterable[str], out: str | Path | None = None) -> FleetInputs:
    """The logs named by LOG, DIR (its CAN logs, recursively, sorted) and @LIST (one a
    line). In a DIR, OUT (`out`) and what is in it are never taken, nor files that are
    not CAN logs by their suffix or, for CSV, their first line (counted in `skipped`)."""
    inputs = FleetInputs()
    args = list(args)
    out_real = os.path.realpath(out) if out is not None else None
    for arg in args:
        if arg.startswith("@"):
            _read_list(arg, inputs)
        elif not _is_url(arg) and Path(arg).is_dir():
            if out_real is not None and _inside(os.path.realpath(arg), out_real):
                raise FleetError(f"{arg}: is the output directory or inside it; nothing to read")
            _scan_dir(Path(arg), out_real, inputs)
        else:
            inputs.logs.append(arg)
    if not inputs.logs:
        skipped = f" ({skipped_text(inputs.skipped)} left out)" if inputs.skipped else ""
        raise FleetError(f"no logs to replay in {' '.join(args)}{skipped}")
    return inputs


def skipped_text(skipped: dict[str, int]) -> str:
    """'JSON sidecar: 2, truth CSV: 2': the files of DIRs left out, by why."""
    return ", ".join(f"{why}: {n}" for why, n in sorted(skipped.items()))


def expand(args: Iterable[str], out: str | Path | None = None) -> list[str]:
    """The logs of `scan`."""
    return scan(args, out).logs


_NAME_CHARS = re.compile(r"[\x00-\x1f\x7f/\\]")
"""What a folder's name cannot hold (a separator, NUL) or should not (control codes)."""
_NAME_MAX = 100


def _safe_stem(base: str) -> str:
    """A log's file name without its format's suffix, as a name for a folder in OUT: no
    separator or control code (each made '_'), no leading dot ('.', '..', hidden), none of
    OUT's own files' names (fleet.json.log -> 'fleet.json_')."""
    stem = base.removesuffix(log_suffix(Path(base))) or base
    stem = _NAME_CHARS.sub("_", stem).lstrip(".")[:_NAME_MAX] or "log"
    if stem.casefold() in FLEET_FILES:
        stem += "_"
    return stem


def names(logs: list[str]) -> list[str]:
    """Each log's output directory name: its file name without the format's suffix
    (`_safe_stem`), unique within the fleet (ignoring case, for case-insensitive file
    systems): a name taken by an earlier log, or that is a later log's own, gets -2,
    -3, ... (the first free one), in the order given."""
    stems = [_safe_stem(log.rstrip("/").rsplit("/", 1)[-1]) for log in logs]
    own = {s.casefold() for s in stems}
    taken: set[str] = set()
    out = []
    for stem in stems:
        name = stem
        if name.casefold() in taken:
            k = 2
            while (free := f"{stem}-{k}".casefold()) in taken or free in own:
                k += 1
            name = f"{stem}-{k}"
        taken.add(name.casefold())
        out.append(name)
    return out


def config_hash(config_path: str | None) -> str:
    """What the outputs depend on besides the log: the resolved config, its DBCs, rollcan.

    The daemon's own files (stats, Prometheus, state file: paths in the environment, as
    $XDG_RUNTIME_DIR) are no replay's output and are left out."""
    config = load_config(config_path)
    config = replace(config, stats_file=None, prometheus_file=None, state_file=None)
    h = hashlib.blake2b(digest_size=16)
    h.update(f"{__version__}\n{config!r}\n".encode())
    for dbc in sorted({config.dbc, config.output.dbc}):
        h.update(Path(dbc).read_bytes())
    return h.hexdigest()


def _content_hash(path: Path) -> str:
    h = hashlib.blake2b(digest_size=16)
    with path.open("rb") as f:
        while chunk := f.read(_HASH_CHUNK):
            h.update(chunk)
    return h.hexdigest()


@dataclass
class _Episodes:
    """Warning episodes from the steps: from a level above NONE back to NONE."""

    def __post_init__(self) -> None:
        self.done: list[dict[str, Any]] = []
        self.open: dict[str, Any] | None = None

    def step(self, result: StepResult) -> None:
        s = result.states
        level = int(s.warning_level)
        if level and self.open is None:
            self.open = {
                "start": result.now,
                "end": result.now,
                "peak_index": -math.inf,
                "peak_roll": 0.0,
                "level": 0,
            }
        if self.open is None:
            return
        if not level:
            self.close(result.now)
            return
        e = self.open
        e["end"] = result.now
        if s.rollover_index > e["peak_index"]:
            e["peak_index"] = float(s.rollover_index)
        if abs(s.phi) > abs(e["peak_roll"]):
            e["peak_roll"] = float(s.phi)
        e["level"] = max(e["level"], level)

    def close(self, now: float) -> None:
        if self.open is not None:
            self.open["end"] = now
            self.open["level"] = WarningLevel(self.open["level"]).name
            self.done.append(self.open)
            self.open = None


def _entry(name: str, log: str, summary: dict, episodes: list[dict]) -> dict[str, Any]:
    """What a worker sends back for one log (small: no per-step data)."""
    rejected = summary["frames_rejected"]
    return {
        "name": name,
        "log": log,
        "status": "ok" if summary["log_file"]["complete"] else "damaged",
        "reason": None,
        "frames_read": summary["frames_read"],
        "frames_decoded": summary["frames_decoded"],
        "frames_ignored": summary["frames_ignored"],
        "frames_rejected": sum(rejected.values()),
        "rejected_by_reason": rejected,
        "signals_rejected": summary["signals_rejected"],
        "error_frames": summary["error_frames"],
        "steps": summary["steps"],
        "log_seconds": summary["log_seconds"],
        "estimator_restarts": summary["estimator_restarts"],
        "anomalies": {
            "time": summary["time"]["by_kind"],
            "reordered": summary["time"]["reordered"],
            "damage": len(summary["log_file"]["damage"]) + summary["log_file"]["damage_not_listed"],
        },
        "episodes": episodes,
    }


def _failed(name: str, log: str, reason: str) -> dict[str, Any]:
    return {"name": name, "log": log, "status": "failed", "reason": reason, "episodes": []}


def _local_copy(log: str, workdir: Path) -> Path:
    """An fsspec URL's file copied under `workdir` (its name kept: the format is in it)."""
    import fsspec

    target = workdir / log.rstrip("/").rsplit("/", 1)[-1]
    # the run's private scratch folder: read once, removed with it
    with fsspec.open(log, "rb") as src, target.open("wb") as dst:  # atomic: scratch
        shutil.copyfileobj(src, dst, _HASH_CHUNK)
    return target


def _recorded(out_dir: Path, content: str, config_key: str) -> dict | None:
    """The entry OUT/<name>/ holds for this log's content and config, if every output it
    names is there with the size it had when the entry was written; None: replay it."""
    try:
        saved = json.loads((out_dir / ENTRY_FILE).read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(saved, dict):
        return None
    if saved.get("content") != content or saved.get("config") != config_key:
        return None
    outputs = saved.get("outputs")
    if not isinstance(outputs, dict) or SUMMARY not in outputs:
        return None  # no sizes: nothing says the outputs are the ones it was written after
    for file, size in outputs.items():
        try:
            if (out_dir / file).stat().st_size != size:
                return None
        except OSError:
            return None
    entry = saved.get("entry")
    return entry if isinstance(entry, dict) else None


def _check_inside(out_dir: Path, out: Path) -> None:
    """OSError if OUT/<name> resolves out of OUT (a link put there)."""
    real, parent = os.path.realpath(out_dir), os.path.realpath(out)
    if os.path.dirname(real) != parent:
        raise OSError(f"{out_dir}: resolves to {real}, outside {out}; remove it")


def replay_one(
    log: str,
    name: str,
    out: str,
    config_path: str | None,
    config_key: str,
    estimates: str = "csv",
) -> dict:
    """Replay one log into OUT/<name>/ (or find it done), on whichever worker runs it.

    OUT/<name>/fleet-entry.json is the mark of a log done: removed before any output is
    touched, written (atomically) after every output it names is in place, with their
    sizes; so an interrupted, failed or other run's work is never taken for this one's.
    Returns the log's entry; never raises for a log that cannot be replayed.
    """
    out_dir = Path(out) / name
    try:
        _check_inside(out_dir, Path(out))
        with tempfile.TemporaryDirectory() as tmp:
            path = _local_copy(log, Path(tmp)) if _is_url(log) else Path(log)
            content = _content_hash(path)
            saved = _recorded(out_dir, content, config_key)
            if saved is not None:
                return {**saved, "name": name, "log": log, DONE_BEFORE: True}
            (out_dir / ENTRY_FILE).unlink(missing_ok=True)
            episodes = _Episodes()
            result = replay(
                path,
                out_dir,
                load_config(config_path),
                progress=None,
                on_step=episodes.step,
                estimates=estimates,  # type: ignore[arg-type]
            )
            episodes.close(result.last_t or 0.0)
            summary = result.as_dict()
            entry = _entry(name, log, summary, episodes.done)
            files = (summary["estimates_file"], summary["output_log"], SUMMARY)
            record = {
                "content": content,
                "config": config_key,
                "outputs": {f: (out_dir / f).stat().st_size for f in files},
                "entry": entry,
            }
            write_atomic(out_dir / ENTRY_FILE, json.dumps(record, indent=2) + "\n")
            return entry
    except (LogError, OSError, ValueError) as exc:
        return _failed(name, log, str(exc))
    except Exception as exc:  # a fleet goes on past any one log's failure
        return _failed(name, log, f"{type(exc).__name__}: {exc}")


Submit = Callable[..., Future]


def _planned_outputs(out: Path, tasks: list[tuple[str, str]], estimates: str) -> Iterator[Path]:
    """Every path a fleet run may write (but the temporary ones)."""
    yield from (out / f for f in FLEET_FILES)
    for log, name in tasks:
        base = Path(log.rstrip("/").rsplit("/", 1)[-1])
        yield out / name / ENTRY_FILE
        yield from (out / name / f for f in output_names(base, estimates))


def _refuse_inputs(
    out: Path, tasks: list[tuple[str, str]], config_path: str | None, estimates: str
) -> None:
    inputs = [Path(log) for log, _ in tasks if not _is_url(log)]
    if config_path is not None:
        inputs.append(Path(config_path))
    try:
        refuse_inputs(_planned_outputs(out, tasks, estimates), inputs)
    except OutputError as exc:
        raise FleetError(str(exc)) from None


def run_fleet(
    logs: list[str],
    out: str | Path,
    config_path: str | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    on_entry: Callable[[dict], None] | None = None,
    estimates: str = "csv",
) -> dict[str, Any]:
    """Replay every log (see the module docstring); returns the fleet summary written as
    OUT/fleet.json. `workers`: local processes (default: the core count; never more
    than the logs); `scheduler`: a Dask distributed scheduler's address instead;
    `on_entry`: called with each log's entry as it is done (with `DONE_BEFORE`).

    FleetError before any work if another run holds OUT (rollcan.offline.out_lock) or a
    log is one of the files the run would write; ValueError naming the extra if
    `estimates` is "mcap" and mcap is missing.
    """
    pa = needs("pyarrow")
    if estimates == "mcap":
        needs_mcap()  # before any log fails for it
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    key = config_hash(config_path) + ("" if estimates == "csv" else f"-{estimates}")
    tasks = list(zip(logs, names(logs), strict=True))
    with contextlib.ExitStack() as held:
        try:
            held.enter_context(out_lock(out))
        except LockedError as exc:
            raise FleetError(str(exc)) from None
        _refuse_inputs(out, tasks, config_path, estimates)
        client = None if scheduler is None else held.enter_context(dask_client(scheduler))
        # A fleet.json left by an earlier run would claim logs this run may replace.
        for f in FLEET_FILES:
            (out / f).unlink(missing_ok=True)
        entries: list[dict | None] = [None] * len(logs)

        def done(i: int, entry: dict) -> None:
            before = bool(entry.pop(DONE_BEFORE, False))  # fleet.json is the same either way
            entries[i] = entry
            if on_entry is not None:
                on_entry({**entry, DONE_BEFORE: before})

        args = (str(out.resolve()), config_path, key, estimates)
        if client is not None:
            _on_dask(client, tasks, args, done)
        else:
            _on_pool(min(workers or os.cpu_count() or 1, len(tasks)), tasks, args, done)
        summary = fleet_summary([e for e in entries if e is not None], key)
        write_tables(pa, summary, out)
        write_atomic(out / "fleet.md", report(summary))
        write_atomic(out / "fleet.json", json.dumps(summary, indent=2) + "\n")  # last
        return summary


def connect_timeout() -> float:
    """Dask's `distributed.comm.timeouts.connect` (30 s unless set, as by
    DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT=60s), in s."""
    import dask.config
    import dask.utils

    value = dask.config.get("distributed.comm.timeouts.connect")
    return float(dask.utils.parse_timedelta(value, default="s") or 0.0)


def dask_client(address: str) -> Any:
    """A `distributed.Client` of the scheduler at `address` (a context manager), or
    FleetError within Dask's connect timeout (`connect_timeout`).

    distributed's Client bounds the TCP connection by that timeout, but then waits for
    the scheduler's handshake without one: a port that accepts and never speaks (not a
    scheduler, a stalled one, a proxy with nothing behind it) hung the command for good.
    So the handshake is made first, under the same timeout, by `distributed.comm.connect`,
    in an event loop of its own (a thread: the caller may be running one).
    """
    distributed = needs("distributed")
    timeout = connect_timeout()
    args = distributed.Security().get_connection_args("client")

    async def handshake() -> None:
        comm = await distributed.comm.connect(address, timeout=timeout, **args)
        await comm.close()

    def probe() -> None:
        asyncio.run(asyncio.wait_for(handshake(), timeout + 1.0))

    try:
        with ThreadPoolExecutor(1, thread_name_prefix="rollcan-dask-probe") as pool:
            pool.submit(probe).result()
    except TimeoutError:  # asyncio.wait_for's (the built-in, since Python 3.11)
        raise FleetError(
            f"the Dask scheduler at {address} did not answer within {timeout:g} s: something "
            "accepts connections there but does not speak Dask's protocol (the wait is "
            "Dask's distributed.comm.timeouts.connect, as "
            "DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT=60s)"
        ) from None
    except (OSError, ValueError) as exc:  # refused, unresolvable, a bad address
        raise FleetError(f"cannot reach the Dask scheduler at {address}: {exc}") from None
    try:
        return distributed.Client(address, timeout=timeout)
    except (OSError, ValueError) as exc:
        raise FleetError(f"cannot reach the Dask scheduler at {address}: {exc}") from None


def _on_dask(
    client: Any, tasks: list[tuple[str, str]], args: tuple, done: Callable[[int, dict], None]
) -> None:
    distributed = needs("distributed")
    futures = {
        client.submit(replay_one, log, name, *args, pure=False): i
        for i, (log, name) in enumerate(tasks)
    }
    for future in distributed.as_completed(futures):
        i = futures[future]
        done(i, _result(future, *tasks[i]))


_started: Any = None
"""In a pool's worker: the queue it says which task it starts on (and its pid)."""
_stopped: Any = None
"""In a pool's worker: the pool's event set once the run is interrupted."""
_in_task = False
"""In a pool's worker: whether it is replaying a log (a SIGINT then interrupts it)."""


def _worker_init(queue: Any, stopped: Any) -> None:
    global _started, _stopped
    _started, _stopped = queue, stopped
    # An idle worker ignores ^C (it ends when the pool shuts down); a busy one stops its
    # replay, which removes its temporary files on the way out.
    signal.signal(signal.SIGINT, _interrupt_task)
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})  # held by the parent


def _interrupt_task(signum: int, frame: Any) -> None:
    if _in_task:
        raise KeyboardInterrupt


def _pool_task(i: int, *args: Any) -> dict:
    global _in_task
    _in_task = True  # first: a SIGINT from here on interrupts the task
    try:
        if _stopped.is_set():  # interrupted before this task began (its SIGINT ignored)
            raise KeyboardInterrupt
        _started.put((i, os.getpid()))  # a SimpleQueue: written through before the task runs
        return replay_one(*args)
    finally:
        _in_task = False


@contextlib.contextmanager
def _sigint_held() -> Iterator[None]:
    """SIGINT held pending for the block, and raised after it. A ^C that lands while the
    pool forks its workers is otherwise lost: CPython runs it in an at-fork hook, which
    reports the KeyboardInterrupt as unraisable, and the run would go on to the end."""
    if not hasattr(signal, "pthread_sigmask"):
        yield
        return
    held = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, held)


def _on_pool(
    workers: int, tasks: list[tuple[str, str]], args: tuple, done: Callable[[int, dict], None]
) -> None:
    """The tasks on local processes. A worker that dies (SIGKILL, the OOM killer) breaks
    its pool: the logs that had not started go on in a fresh pool, each log that was
    running then is retried alone in a pool of its own, and only a log that breaks its
    own pool is reported failed."""
    pending = list(range(len(tasks)))
    suspects: set[int] = set()
    while pending:
        batch = [i for i in pending if i not in suspects]
        if batch:
            size = min(workers, len(batch))
        else:
            batch, size = [pending[0]], 1
        finished, running, broken = _pool_round(batch, size, tasks, args, done)
        pending = [i for i in pending if i not in finished]
        if broken is None:
            continue
        if not running:  # the pool broke with no task running: no log to blame or retry
            for i in batch:
                if i not in finished:
                    done(i, _failed(tasks[i][1], tasks[i][0], f"worker failed: {broken}"))
            pending = [i for i in pending if i not in batch]
            continue
        for i in running:
            if i in suspects:
                done(i, _failed(tasks[i][1], tasks[i][0], _crashed(broken)))
                pending.remove(i)
            else:
                suspects.add(i)


def _crashed(broken: BaseException) -> str:
    return (
        "worker failed: its process died while replaying this log, and again when the "
        f"log was replayed alone (killed, or out of memory?): {type(broken).__name__}"
    )


def _pool_round(
    batch: list[int],
    size: int,
    tasks: list[tuple[str, str]],
    args: tuple,
    done: Callable[[int, dict], None],
) -> tuple[set[int], list[int], BaseException | None]:
    """One pool over `batch`: (finished, running when the pool broke, what broke it)."""
    import multiprocessing

    started: multiprocessing.SimpleQueue[tuple[int, int]] = multiprocessing.SimpleQueue()
    ran: dict[int, int] = {}  # task -> the pid of the worker that started it

    def drain() -> None:  # as it goes: a full pipe would block the workers
        while not started.empty():
            i, pid = started.get()
            ran[i] = pid

    finished: set[int] = set()
    broken: BaseException | None = None
    stopped = multiprocessing.Event()
    pool = ProcessPoolExecutor(
        max_workers=size, initializer=_worker_init, initargs=(started, stopped)
    )
    try:
        with _sigint_held():  # the workers start on the first submit
            futures = {
                pool.submit(_pool_task, i, tasks[i][0], tasks[i][1], *args): i for i in batch
            }
        for future in as_completed(futures):
            drain()
            i = futures[future]
            try:
                entry = future.result()
            except BrokenProcessPool as exc:
                broken = exc
                continue
            except Exception as exc:  # a task that could not be sent or returned
                entry = _failed(
                    tasks[i][1], tasks[i][0], f"worker failed: {type(exc).__name__}: {exc}"
                )
            finished.add(i)
            done(i, entry)
    except BaseException:
        # An interrupt (or the caller's error): every worker stops, even if the SIGINT came
        # to this process alone or before a worker was forked. The event stops the tasks
        # not begun (the pool has already queued some); the signal, the ones replaying.
        stopped.set()
        drain()
        workers = {pid for i, pid in ran.items() if i not in finished}
        workers |= set(getattr(pool, "_processes", None) or ())  # the pool's, by pid
        for pid in workers:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGINT)
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
    drain()
    started.close()
    return finished, sorted(set(ran) - finished), broken


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextlib.contextmanager
def dask_processes(workers: int = 2, timeout: float = 60.0) -> Iterator[str]:
    """A `dask scheduler` and `workers` `dask worker` processes (one thread each) on
    127.0.0.1, as a cluster's machines would run them (the `dask` command beside this
    interpreter); yields the scheduler's address once every worker has joined (or raises
    after `timeout` s), and ends the processes after."""
    distributed = needs("distributed")
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    dask = str(Path(sys.executable).parent / "dask")
    local = ["--host", "127.0.0.1", "--no-dashboard"]
    scheduler = [dask, "scheduler", "--port", str(port), *local]
    procs = [subprocess.Popen(scheduler, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        for _ in range(workers):
            worker = [dask, "worker", address, "--nthreads", "1", *local]
            procs.append(
                subprocess.Popen(worker, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            )
        deadline = time.monotonic() + timeout
        while True:
            try:  # the scheduler may not listen yet: connecting fails until it does
                with distributed.Client(address, timeout=5) as client:
                    client.wait_for_workers(workers, timeout=max(1.0, deadline - time.monotonic()))
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.5)
        yield address
    finally:
        for proc in reversed(procs):
            proc.terminate()
        for proc in procs:
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()


def _result(future: Any, log: str, name: str) -> dict:
    try:
        return future.result()
    except Exception as exc:  # the worker itself was lost
        return _failed(name, log, f"worker failed: {type(exc).__name__}: {exc}")


def _row(entry: dict) -> dict[str, Any]:
    episodes = entry["episodes"]
    anomalies = entry.get("anomalies")
    return {
        "name": entry["name"],
        "log": entry["log"],
        "status": entry["status"],
        "reason": entry["reason"],
        "frames_read": entry.get("frames_read"),
        "frames_decoded": entry.get("frames_decoded"),
        "frames_rejected": entry.get("frames_rejected"),
        "steps": entry.get("steps"),
        "log_seconds": entry.get("log_seconds"),
        "time_anomalies": sum(anomalies["time"].values()) if anomalies else None,
        "damage": anomalies["damage"] if anomalies else None,
        "episodes": len(episodes),
        "peak_index": max((e["peak_index"] for e in episodes), default=None),
        "peak_roll": max((abs(e["peak_roll"]) for e in episodes), default=None),
    }


def fleet_summary(entries: list[dict], key: str) -> dict[str, Any]:
    """fleet.json: every log's entry, in the order given, and the fleet's table."""
    return {"config": key, "logs": entries, "table": [_row(e) for e in entries]}


def episodes_of(summary: dict) -> list[dict[str, Any]]:
    """Every warning episode of the fleet, with its log, the closest calls first."""
    rows = [
        {"name": e["name"], "log": e["log"], **ep} for e in summary["logs"] for ep in e["episodes"]
    ]
    return sorted(rows, key=lambda r: (-r["peak_index"], r["name"], r["start"]))


def write_tables(pa: Any, summary: dict, out: Path) -> None:
    """fleet.parquet (one row per log) and episodes.parquet (one per warning episode)."""
    import pyarrow.parquet as pq

    schema = pa.schema(
        [
            ("name", pa.string()),
            ("log", pa.string()),
            ("start", pa.float64()),
            ("end", pa.float64()),
            ("peak_index", pa.float64()),
            ("peak_roll", pa.float64()),
            ("level", pa.string()),
        ]
    )
    with Staged() as staged:
        table = pa.Table.from_pylist(summary["table"])
        with naming(out / "fleet.parquet"):  # pyarrow's EFBIG names no file
            pq.write_table(table, staged.path(out / "fleet.parquet"))
        episodes = pa.Table.from_pylist(episodes_of(summary), schema=schema)
        with naming(out / "episodes.parquet"):
            pq.write_table(episodes, staged.path(out / "episodes.parquet"))
        staged.commit()


def report(summary: dict, shown: int = 20) -> str:
    """fleet.md: the closest calls first, then the logs that failed or were damaged."""
    table = summary["table"]
    ok = [r for r in table if r["status"] != "failed"]
    lines = [
        "# Fleet replay",
        "",
        f"{len(table)} logs: {len(ok)} replayed "
        f"({sum(r['status'] == 'damaged' for r in table)} damaged), "
        f"{len(table) - len(ok)} failed; "
        f"{sum((r['log_seconds'] or 0.0) for r in ok) / 3600:.2f} h of log, "
        f"{sum(r['episodes'] for r in table)} warning episodes.",
        "",
        "## Closest calls",
        "",
        "| log | start s | end s | peak rollover index | peak roll deg | level |",
        "|---|---:|---:|---:|---:|---|",
    ]
    for e in episodes_of(summary)[:shown]:
        lines.append(
            f"| {e['name']} | {e['start']:.2f} | {e['end']:.2f} | {e['peak_index']:.3f} | "
            f"{math.degrees(e['peak_roll']):.2f} | {e['level']} |"
        )
    bad = [r for r in table if r["status"] != "ok"]
    if bad:
        lines += ["", "## Failed or damaged", "", "| log | status | reason |", "|---|---|---|"]
        for r in bad:
            lines.append(
                f"| {r['name']} | {r['status']} | {r['reason'] or 'see its summary.json'} |"
            )
    return "\n".join(lines) + "\n"
