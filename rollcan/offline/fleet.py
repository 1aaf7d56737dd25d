"""Fleet replay: many logs, one `replay` each, on local worker processes or a Dask cluster.

    rollcan replay LOG... | DIR | @LIST -o OUT [--workers N | --scheduler tcp://HOST:8786]

Each log is replayed by `rollcan.offline.replay.replay` into OUT/<log name>/ by a worker
(`replay_one`, a plain function: a process of a local pool, or a Dask worker); what comes
back is a small `entry` (counts, anomalies, every warning episode) that the caller
gathers into OUT/fleet.json, OUT/fleet.parquet (one row per log), OUT/episodes.parquet
(one row per warning episode) and OUT/fleet.md (the closest calls first). Nothing here
changes what one replay computes.

Resumable: OUT/<name>/fleet-entry.json records the log's content hash and the config's;
a log whose entry matches both is not replayed again. A log that fails (unreadable, no
frames, a worker lost) is an entry with its reason; the others go on.

Logs are paths the workers can see, or fsspec URLs (copied to a local temporary file on
the worker first); OUT must be a directory every worker can write. `dask_processes`
starts a scheduler and workers on 127.0.0.1, to try a cluster run on one machine.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rollcan import __version__
from rollcan.estimation.signals import WarningLevel
from rollcan.gateway.config import load_config
from rollcan.gateway.step import StepResult
from rollcan.offline.logfile import FORMATS, LogError
from rollcan.offline.replay import log_suffix, replay

ENTRY_FILE = "fleet-entry.json"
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


def expand(args: Iterable[str]) -> list[str]:
    """The logs named by LOG, DIR (its logs, recursively, sorted) and @LIST (one a line)."""
    logs: list[str] = []
    args = list(args)
    for arg in args:
        if arg.startswith("@"):
            listing = Path(arg[1:])
            if not listing.is_file():
                raise FleetError(f"{listing}: no such list of logs")
            lines = [line.strip() for line in listing.read_text().splitlines()]
            logs += [line for line in lines if line and not line.startswith("#")]
        elif not _is_url(arg) and Path(arg).is_dir():
            logs += sorted(str(p) for p in Path(arg).rglob("*") if p.is_file() and _is_log(p))
        else:
            logs.append(arg)
    if not logs:
        raise FleetError(f"no logs to replay in {' '.join(args)}")
    return logs


def names(logs: list[str]) -> list[str]:
    """Each log's output directory name: its file name without the format's suffix, made
    unique by -2, -3, ... in the order given."""
    seen: dict[str, int] = {}
    out = []
    for log in logs:
        base = log.rstrip("/").rsplit("/", 1)[-1]
        stem = base.removesuffix(log_suffix(Path(base))) or base
        seen[stem] = seen.get(stem, 0) + 1
        out.append(stem if seen[stem] == 1 else f"{stem}-{seen[stem]}")
    return out


def config_hash(config_path: str | None) -> str:
    """What the outputs depend on besides the log: the resolved config, its DBCs, rollcan."""
    config = load_config(config_path)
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
    with fsspec.open(log, "rb") as src, target.open("wb") as dst:
        shutil.copyfileobj(src, dst, _HASH_CHUNK)
    return target


def _recorded(out_dir: Path, content: str, config_key: str) -> dict | None:
    """The entry OUT/<name>/ holds for this log's content and config, if its outputs are
    all there (summary.json and the files it names); None: replay it."""
    try:
        saved = json.loads((out_dir / ENTRY_FILE).read_text())
        summary = json.loads((out_dir / "summary.json").read_text())
    except (OSError, ValueError):
        return None
    if saved.get("content") != content or saved.get("config") != config_key:
        return None
    outputs = (summary.get("estimates_file"), summary.get("output_log"))
    if not all(isinstance(f, str) and (out_dir / f).is_file() for f in outputs):
        return None
    return saved["entry"]


def replay_one(
    log: str,
    name: str,
    out: str,
    config_path: str | None,
    config_key: str,
    estimates: str = "csv",
) -> dict:
    """Replay one log into OUT/<name>/ (or find it done), on whichever worker runs it.

    Returns the log's entry; never raises for a log that cannot be replayed.
    """
    out_dir = Path(out) / name
    try:
        with tempfile.TemporaryDirectory() as tmp:
            path = _local_copy(log, Path(tmp)) if _is_url(log) else Path(log)
            content = _content_hash(path)
            saved = _recorded(out_dir, content, config_key)
            if saved is not None:
                return saved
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
            record = {"content": content, "config": config_key, "entry": entry}
            (out_dir / ENTRY_FILE).write_text(json.dumps(record, indent=2) + "\n")
            return entry
    except (LogError, OSError, ValueError) as exc:
        return _failed(name, log, str(exc))
    except Exception as exc:  # a fleet goes on past any one log's failure
        return _failed(name, log, f"{type(exc).__name__}: {exc}")


Submit = Callable[..., Future]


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
    OUT/fleet.json. `workers`: local processes (default: the core count); `scheduler`: a
    Dask distributed scheduler's address instead."""
    pa = needs("pyarrow")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    key = config_hash(config_path) + ("" if estimates == "csv" else f"-{estimates}")
    entries: list[dict | None] = [None] * len(logs)
    tasks = list(zip(logs, names(logs), strict=True))
    absolute = str(out.resolve())
    if scheduler is not None:
        distributed = needs("distributed")
        with distributed.Client(scheduler) as client:
            futures = {
                client.submit(
                    replay_one, log, name, absolute, config_path, key, estimates, pure=False
                ): i
                for i, (log, name) in enumerate(tasks)
            }
            for future in distributed.as_completed(futures):
                i = futures[future]
                entries[i] = entry = _result(future, *tasks[i])
                if on_entry is not None:
                    on_entry(entry)
    else:
        with ProcessPoolExecutor(max_workers=workers or os.cpu_count() or 1) as pool:
            futures = {
                pool.submit(replay_one, log, name, absolute, config_path, key, estimates): i
                for i, (log, name) in enumerate(tasks)
            }
            for future in as_completed(futures):
                i = futures[future]
                entries[i] = entry = _result(future, *tasks[i])
                if on_entry is not None:
                    on_entry(entry)
    summary = fleet_summary([e for e in entries if e is not None], key)
    (out / "fleet.json").write_text(json.dumps(summary, indent=2) + "\n")
    write_tables(pa, summary, out)
    (out / "fleet.md").write_text(report(summary))
    return summary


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

    pq.write_table(pa.Table.from_pylist(summary["table"]), out / "fleet.parquet")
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
    pq.write_table(
        pa.Table.from_pylist(episodes_of(summary), schema=schema), out / "episodes.parquet"
    )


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
