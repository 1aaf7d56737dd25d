"""Section 6: `rollcan replay` as a user runs it (whole process), one log and a fleet.

- one log: `rollcan replay LOG -o OUT` in a fresh process on the one-hour bench log
  (the columnar path, the default), and with --per-frame; wall and CPU time of the child
  (getrusage), frames/s and times real time, against the baseline (python-can LogReader +
  cantools decode of every frame, in this process, right after);
- fleet: 16 copies of the ten-minute bench log, `--workers 1` against `--workers 2`, then
  `--scheduler` on a Dask LocalCluster of two one-thread worker processes and on a `dask
  scheduler` with two `dask worker` processes on 127.0.0.1 (each cluster started before
  the timing; wall time of the whole command), and whether each run's fleet.json is the
  `--workers 1` run's byte for byte;
- peak RSS of `rollcan replay` on a log of about 2 GB (the one-hour log written over and
  over, each copy's stamps moved on by its length), the child's ru_maxrss.

Usage: .venv/bin/python scripts/bench_fleet.py [--skip-rss] (prints the figures as JSON).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))

import bench_log  # noqa: E402
import can  # noqa: E402
import numpy as np  # noqa: E402
from bench_common import Figure  # noqa: E402

ROLLCAN = [sys.executable, "-m", "rollcan"]


def _peak_rss_mb(pid: int) -> float | None:
    """VmHWM of a running process, MB (None once it is gone)."""
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        return None
    return None


def child(args: list[str]) -> dict[str, float]:
    """Wall s, CPU s (user + system) and peak RSS MB of one child process.

    The peak is the child's own VmHWM, read every 50 ms while it runs (a high-water mark:
    the last read is within 50 ms of its end): getrusage's ru_maxrss of children also
    counts the parent's pages a forked child had before its exec.
    """
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    # cwd: `python -m rollcan` imports the rollcan of this checkout.
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=ROOT)
    peak = 0.0
    while proc.poll() is None:
        hwm = _peak_rss_mb(proc.pid)
        if hwm is not None:
            peak = max(peak, hwm)
        time.sleep(0.05)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return {"wall": wall, "cpu": cpu, "rss_mb": peak, "status": proc.returncode}


def baseline(log: Path, db) -> dict[str, float]:
    """LogReader + cantools decode of every frame, in this process."""
    wall, cpu = time.perf_counter(), time.process_time()
    n = 0
    decode = db.decode_message
    with can.LogReader(log) as reader:
        for msg in reader:
            decode(msg.arbitration_id, msg.data)
            n += 1
    return {"wall": time.perf_counter() - wall, "cpu": time.process_time() - cpu, "frames": n}


def single(cache: Path, repeats: int) -> dict:
    log, traffic = bench_log.one_hour_log(cache, 3600.0)
    _, db = bench_log.bench_database(cache)
    out = cache / "single-out"
    runs = []
    for _ in range(repeats):
        shutil.rmtree(out, ignore_errors=True)
        columnar = child([*ROLLCAN, "replay", str(log), "-o", str(out)])
        shutil.rmtree(out, ignore_errors=True)
        base = baseline(log, db)
        runs.append({"columnar": columnar, "baseline": base})
    shutil.rmtree(out, ignore_errors=True)
    per_frame = child([*ROLLCAN, "replay", str(log), "-o", str(out), "--per-frame"])
    seconds = float(traffic.t[-1] - traffic.t[0])
    return {"frames": len(traffic), "log_seconds": seconds, "runs": runs, "per_frame": per_frame}


def fleet(cache: Path, repeats: int) -> dict:
    log, _ = bench_log.one_hour_log(cache, 600.0)
    logs = cache / "fleet-logs"
    logs.mkdir(exist_ok=True)
    for k in range(16):
        target = logs / f"drive{k:02d}.log"
        if not target.exists():
            shutil.copy(log, target)
    from distributed import LocalCluster

    from rollcan.offline.fleet import dask_processes

    def run(key: str, how: list[str]) -> dict:
        out = cache / f"fleet-out-{key}"
        shutil.rmtree(out, ignore_errors=True)
        result = child([*ROLLCAN, "replay", str(logs), "-o", str(out), *how])
        result["fleet_json"] = (out / "fleet.json").read_bytes()
        shutil.rmtree(out, ignore_errors=True)
        return result

    runs = []
    for _ in range(repeats):
        row = {str(w): run(str(w), ["--workers", str(w)]) for w in (1, 2)}
        with LocalCluster(
            n_workers=2, threads_per_worker=1, host="127.0.0.1", dashboard_address=None
        ) as cluster:
            row["localcluster"] = run("localcluster", ["--scheduler", cluster.scheduler_address])
        with dask_processes(2) as address:
            row["scheduler"] = run("scheduler", ["--scheduler", address])
        reference = row["1"].pop("fleet_json")
        for result in row.values():
            result["same_fleet_json"] = result.pop("fleet_json", reference) == reference
        runs.append(row)
    return {"logs": 16, "log_seconds_each": 600.0, "runs": runs}


def big_log(cache: Path, gigabytes: float = 2.0) -> Path:
    """The one-hour log repeated, stamps moved on, to about `gigabytes` (cached)."""
    log, traffic = bench_log.one_hour_log(cache, 3600.0)
    target = cache / f"bus-{gigabytes:g}GB.log"
    if target.exists():
        return target
    text = log.read_bytes()
    length = float(traffic.t[-1] - traffic.t[0]) + 0.01
    copies = max(1, round(gigabytes * 1e9 / len(text)))
    tmp = target.with_suffix(".tmp")
    with tmp.open("wb") as out:
        for k in range(copies):
            if k == 0:
                out.write(text)
                continue
            shift = k * length
            out.write(b"\n".join(_shifted(line, shift) for line in text.split(b"\n")))
    tmp.replace(target)
    return target


def _shifted(line: bytes, shift: float) -> bytes:
    """A candump line with its stamp moved on by `shift` s."""
    if not line:
        return line
    close = line.index(b")")
    return b"(%.6f)%s" % (float(line[1:close]) + shift, line[close + 1 :])


def rss(cache: Path) -> dict:
    log = big_log(cache)
    out = cache / "rss-out"
    shutil.rmtree(out, ignore_errors=True)
    result = child([*ROLLCAN, "replay", str(log), "-o", str(out)])
    shutil.rmtree(out, ignore_errors=True)
    return {"bytes": log.stat().st_size, **result}


def figures(result: dict) -> list[Figure]:
    """The section's figures from `single`, `fleet` and `rss` results."""
    figs = []
    if "single" in result:
        r = result["single"]
        n, seconds = r["frames"], r["log_seconds"]
        runs = r["runs"]
        note = f"{n:,} frames, {seconds:,.0f} s of log; `rollcan replay LOG -o OUT`, a new process"
        rate = Figure(
            "6 replay",
            "rollcan replay (process), frames/s",
            "frames/s",
            [n / x["columnar"]["wall"] for x in runs],
            note=note,
        )
        rate.extra["peer"] = float(np.median([n / x["baseline"]["wall"] for x in runs]))
        figs += [
            rate,
            Figure(
                "6 replay",
                "baseline LogReader + cantools decode all, frames/s",
                "frames/s",
                [n / x["baseline"]["wall"] for x in runs],
            ),
            Figure(
                "6 replay",
                "rollcan replay (process), x real time",
                "x",
                [seconds / x["columnar"]["wall"] for x in runs],
            ),
            Figure(
                "6 replay",
                "rollcan replay (process), CPU",
                "s",
                [x["columnar"]["cpu"] for x in runs],
                note="user + system of the process",
            ),
            Figure("6 replay", "baseline, CPU", "s", [x["baseline"]["cpu"] for x in runs]),
            Figure(
                "6 replay",
                "rollcan replay --per-frame (process), x real time",
                "x",
                [seconds / r["per_frame"]["wall"]],
                note=f"CPU {r['per_frame']['cpu']:.1f} s",
            ),
            Figure(
                "6 replay",
                "rollcan replay (process), peak RSS",
                "MB",
                [x["columnar"]["rss_mb"] for x in runs],
            ),
        ]
    if "fleet" in result:
        runs = result["fleet"]["runs"]
        how = {
            "1": "--workers 1",
            "2": "--workers 2",
            "localcluster": "Dask LocalCluster, 2 worker processes",
            "scheduler": "dask scheduler + 2 dask worker processes",
        }
        walls = {
            key: Figure(
                "6 fleet", f"16 ten-minute logs, {name}, wall", "s", [x[key]["wall"] for x in runs]
            )
            for key, name in how.items()
            if key in runs[0]
        }
        figs += walls.values()
        figs.append(
            Figure(
                "6 fleet",
                "speedup --workers 2 / --workers 1",
                "x",
                [a / b for a, b in zip(walls["1"].runs, walls["2"].runs, strict=True)],
                note="each pair run back to back",
            )
        )
        if "scheduler" in runs[0]:
            differ = [sum(not r["same_fleet_json"] for r in x.values()) for x in runs]
            figs.append(
                Figure(
                    "6 fleet",
                    "runs whose fleet.json differs from --workers 1's",
                    "runs",
                    differ,
                    note="per repeat, of --workers 2, LocalCluster, scheduler + 2 workers",
                )
            )
    if "rss" in result:
        r = result["rss"]
        figs.append(
            Figure(
                "6 rss",
                "rollcan replay of a 2 GB log, peak RSS",
                "MB",
                [r["rss_mb"]],
                note=f"{r['bytes'] / 1e9:.2f} GB, {r['wall']:.0f} s wall, {r['cpu']:.0f} s CPU",
            )
        )
    return figs


def run(cache: Path, repeats: int = 2) -> list[Figure]:
    """Section 6 for scripts/bench."""
    return figures(
        {"single": single(cache, repeats), "fleet": fleet(cache, repeats), "rss": rss(cache)}
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--sections", default="single,fleet,rss")
    args = parser.parse_args()
    cache = ROOT / "out" / "bench"
    cache.mkdir(parents=True, exist_ok=True)
    result = {"load_at_start": os.getloadavg()}
    sections = args.sections.split(",")
    if "single" in sections:
        result["single"] = single(cache, args.repeats)
    if "fleet" in sections:
        result["fleet"] = fleet(cache, args.repeats)
    if "rss" in sections:
        result["rss"] = rss(cache)
    result["load_at_end"] = os.getloadavg()
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
