"""Replay and fleet outputs: nothing lost, nothing overwritten.

Each test is one way outputs could destroy an input, lie about a run or escape OUT, on
real logs of the simulator, mostly through real `rollcan` processes: every output written
under a temporary name and renamed into place, never over an input, a resume that cannot
take other work for its own, one run per OUT, no path outside it, OUT never read as input.
"""

from __future__ import annotations

import codecs
import gzip
import json
import os
import resource
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import can
import pytest

import rollcan
from rollcan.cli import main
from rollcan.sim.scenarios import write_scenario

SOURCE = str(Path(rollcan.__file__).parents[1])
"""The rollcan these tests import: the one the `rollcan` processes must run too."""


def rollcan_cmd(*args: str, cwd: Path | None = None, fsize: int | None = None, **popen):
    """`rollcan ARGS` as a process (`fsize`: its `ulimit -f`, in bytes)."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([SOURCE, os.environ.get("PYTHONPATH", "")])}

    def limit() -> None:
        if fsize is not None:
            resource.setrlimit(resource.RLIMIT_FSIZE, (fsize, fsize))

    argv = [sys.executable, "-m", "rollcan", "-q", *args]
    kwargs = {"cwd": cwd, "env": env, "text": True, "preexec_fn": limit, **popen}
    if "stdout" in popen:
        return subprocess.Popen(argv, **kwargs)
    return subprocess.run(argv, capture_output=True, timeout=300, **kwargs)


def _shifted(src: Path, dst: Path, copies: int) -> Path:
    """`copies` of a candump log one after the other, each on its own stretch of time."""
    lines = src.read_text().splitlines()
    stamps = [float(line[1 : line.index(")")]) for line in lines]
    span = stamps[-1] - stamps[0] + 0.01
    with dst.open("w") as f:
        for k in range(copies):
            for t, line in zip(stamps, lines, strict=True):
                f.write(f"({t + k * span:.6f}){line[line.index(')') + 1 :]}\n")
    return dst


@pytest.fixture(scope="module")
def drives(tmp_path_factory, plant_run) -> list[Path]:
    """Three straight drives of 20 s with different noise (different contents)."""
    root = tmp_path_factory.mktemp("drives")
    drives = []
    for seed in (0, 1, 2):
        log = write_scenario(plant_run("straight"), root / "sim", seed=seed).log
        drives.append(log.rename(root / f"s{seed}.log"))  # named s0, s1, s2 in a fleet
    return drives


@pytest.fixture(scope="module")
def big(drives, tmp_path_factory) -> Path:
    """200 s of driving (a replay of a second or more), as one candump log."""
    return _shifted(drives[0], tmp_path_factory.mktemp("big") / "big.log", 10)


def _files(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file()}


def _temporaries(folder: Path) -> list[Path]:
    """Hidden files left in `folder` (every temporary name is hidden), but a held lock."""
    return [p for p in folder.rglob(".*") if p.name != ".rollcan-replay.lock"]


def _one_error_line(stderr: str) -> str:
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert len(lines) == 1, stderr
    assert lines[0].startswith("error: ")
    return lines[0]


# --- row 1: never over an input; temporary files renamed into place -------------------


@pytest.mark.parametrize("how", ["copy", "symlink", "hardlink"])
def test_an_output_that_is_the_input_is_refused_and_the_recording_kept(big, tmp_path, how):
    same = tmp_path / "same"
    same.mkdir()
    log = same / "output.log"
    if how == "copy":
        shutil.copy(big, log)
    else:
        original = tmp_path / "drive.log"
        shutil.copy(big, original)
        (log.symlink_to if how == "symlink" else log.hardlink_to)(original)
        log = original  # the input, which out/output.log is
    before = big.read_bytes()
    given = same / "output.log" if how == "copy" else log
    done = rollcan_cmd("replay", str(given), "-o", str(same))
    assert done.returncode == 2
    line = _one_error_line(done.stderr)
    assert "output.log" in line and "input" in line
    assert log.read_bytes() == before  # the recording is whole
    assert sorted(p.name for p in same.iterdir()) == ["output.log"]  # nothing else written


def test_a_fleet_log_that_is_an_output_of_the_run_is_refused(drives, tmp_path):
    out = tmp_path / "out"
    first = rollcan_cmd("replay", str(drives[0]), "-o", str(out / "s0"))
    assert first.returncode == 0, first.stderr
    recording = out / "s0" / "output.log"  # now taken as a recording of its own
    before = recording.read_bytes()
    copy = tmp_path / "s0" / "s0.log"  # named s0: its outputs go to OUT/s0/
    copy.parent.mkdir()
    shutil.copy(drives[0], copy)
    done = rollcan_cmd("replay", str(recording), str(copy), "-o", str(out), "--workers", "1")
    assert done.returncode == 2
    assert str(recording) in _one_error_line(done.stderr)
    assert recording.read_bytes() == before
    assert not (out / "fleet.json").exists()


def test_a_failed_write_leaves_the_old_outputs_and_names_the_file(big, tmp_path):
    out = tmp_path / "out"
    assert rollcan_cmd("replay", str(big), "-o", str(out)).returncode == 0
    before = _files(out)
    config = tmp_path / "rollcan.toml"
    config.write_text("rate_hz = 50.0\n")
    done = rollcan_cmd("replay", str(big), "-o", str(out), "--config", str(config), fsize=300_000)
    assert done.returncode == 2
    line = _one_error_line(done.stderr)
    assert "File too large" in line and str(out / "estimates.csv") in line  # row 16
    assert _files(out) == before  # nothing overwritten, nothing partial
    assert not _temporaries(out)
    fresh = tmp_path / "fresh"  # and into a new folder: no empty or partial file at all
    done = rollcan_cmd("replay", str(big), "-o", str(fresh), fsize=300_000)
    assert done.returncode == 2
    assert list(fresh.iterdir()) == []


# --- row 2: a resume that cannot lie ----------------------------------------------------


def _outputs(folder: Path) -> dict[str, bytes]:
    """A replay's outputs that are the same for the same work (summary.json holds times)."""
    return {name: (folder / name).read_bytes() for name in ("estimates.csv", "output.log")}


def _state(folder: Path) -> dict[str, tuple[int, int]]:
    state = {}
    for path in folder.iterdir():
        try:
            st = path.stat()
        except FileNotFoundError:  # gone between the listing and the stat: a change
            continue
        state[path.name] = (st.st_size, st.st_mtime_ns)
    return state


def _interrupt_when_changed(proc: subprocess.Popen, folder: Path, timeout: float = 60) -> None:
    """SIGINT to `proc`'s process group (as a terminal's ^C) once `folder` changes; then
    waits for every process holding its pipes (a worker left running would hold them)."""
    before = _state(folder)
    deadline = time.monotonic() + timeout
    while _state(folder) == before:
        assert proc.poll() is None, "the run ended before it changed anything"
        assert time.monotonic() < deadline
        time.sleep(0.005)
    os.killpg(proc.pid, signal.SIGINT)
    proc.communicate(timeout=120)


# A ^C once went unheeded (the run finished, status 0) when it landed while the pool
# forked its worker: CPython ran it in an at-fork hook and dropped it. Here the ^C is
# sent as soon as the run touches OUT, which often lands there.
def test_a_rerun_after_an_interrupted_run_of_another_config_replays_again(big, tmp_path):
    res = tmp_path / "res"
    full = rollcan_cmd("replay", str(big), "-o", str(res), "--workers", "1")
    assert full.returncode == 0, full.stderr
    whole = _outputs(res / "big")
    claimed = json.loads((res / "fleet.json").read_text())
    config = tmp_path / "rollcan.toml"
    config.write_text("rate_hz = 50.0\n")
    other = rollcan_cmd(
        "replay", str(big), "-o", str(res), "--workers", "1", "--config", str(config),
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True,
    )  # fmt: skip
    # Interrupted once it has begun (its lock, then the fleet files removed). Timed by
    # res/big's first change instead, the SIGINT could land after the run had finished.
    _interrupt_when_changed(other, res)
    assert other.returncode == 130  # interrupted, not finished
    assert _outputs(res / "big") == whole  # the old outputs, never a part of the new
    assert not _temporaries(res)
    again = rollcan_cmd("replay", str(big), "-o", str(res), "--workers", "1")
    assert again.returncode == 0, again.stderr
    assert _outputs(res / "big") == whole
    assert json.loads((res / "fleet.json").read_text()) == claimed


def test_a_sigint_to_the_fleet_process_alone_stops_its_workers_too(big, tmp_path):
    """`kill -INT` to the run, not its group: the running replay is interrupted as well
    (not left to finish, or to hold the run's pipes), and leaves nothing behind."""
    res = tmp_path / "res"
    res.mkdir()
    run = rollcan_cmd(
        "replay", str(big), "-o", str(res), "--workers", "1",
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True,
    )  # fmt: skip
    deadline = time.monotonic() + 60
    while not (res / "big").exists():  # the worker has begun the replay
        assert run.poll() is None and time.monotonic() < deadline
        time.sleep(0.005)
    os.kill(run.pid, signal.SIGINT)
    start = time.monotonic()
    run.communicate(timeout=120)  # every process holding the run's pipes has ended
    print(f"ended {time.monotonic() - start:.2f} s after the SIGINT")
    assert run.returncode == 130
    assert not (res / "fleet.json").exists()
    assert not (res / "big" / "fleet-entry.json").exists()
    assert not _temporaries(res)


def test_a_rerun_after_a_full_disk_does_not_take_a_truncated_output(big, tmp_path):
    res = tmp_path / "res"
    assert rollcan_cmd("replay", str(big), "-o", str(res), "--workers", "1").returncode == 0
    whole = (res / "big" / "estimates.csv").read_bytes()
    config = tmp_path / "rollcan.toml"
    config.write_text("rate_hz = 50.0\n")
    full = rollcan_cmd(
        "replay", str(big), "-o", str(res), "--workers", "1", "--config", str(config),
        fsize=1_000_000,
    )  # fmt: skip
    assert full.returncode != 0 and "File too large" in full.stderr
    again = rollcan_cmd("replay", str(big), "-o", str(res), "--workers", "1")
    assert again.returncode == 0, again.stderr
    assert (res / "big" / "estimates.csv").read_bytes() == whole


def test_an_output_cut_after_the_run_is_replayed_again(drives, tmp_path):
    res = tmp_path / "res"
    args = ("replay", str(drives[0]), str(drives[1]), "-o", str(res), "--workers", "1")
    assert rollcan_cmd(*args).returncode == 0
    estimates = res / "s0" / "estimates.csv"
    whole = estimates.read_bytes()
    with estimates.open("r+b") as f:
        f.truncate(len(whole) // 2)
    again = rollcan_cmd(*args)
    assert again.returncode == 0, again.stderr
    assert estimates.read_bytes() == whole


# --- row 3: names unique within a fleet ---------------------------------------------------


def test_names_are_unique_even_against_a_log_of_that_name(drives, tmp_path):
    a, b = tmp_path / "a" / "drive.log", tmp_path / "b" / "drive.log"
    third = tmp_path / "drive-2.log"
    for src, dst in zip(drives, (a, b, third), strict=True):
        dst.parent.mkdir(exist_ok=True)
        shutil.copy(src, dst)
    out = tmp_path / "out"
    done = rollcan_cmd("replay", str(a), str(b), str(third), "-o", str(out), "--workers", "2")
    assert done.returncode == 0, done.stderr
    logs = json.loads((out / "fleet.json").read_text())["logs"]
    assert len({e["name"] for e in logs}) == 3
    for entry in logs:  # each log's outputs are in its own folder, and are its own
        summary = json.loads((out / entry["name"] / "summary.json").read_text())
        assert summary["log"] == entry["log"]
    assert sorted(e["log"] for e in logs) == sorted(map(str, (a, b, third)))


# --- row 4: one run per OUT ---------------------------------------------------------------


def test_a_second_run_on_the_same_out_is_refused_naming_the_first(big, drives, tmp_path, capsys):
    res = tmp_path / "res"
    res.mkdir()
    first = rollcan_cmd(
        "replay", str(big), "-o", str(res), "--workers", "1",
        stdout=subprocess.PIPE, stderr=subprocess.PIPE,
    )  # fmt: skip
    deadline = time.monotonic() + 60
    while not (res / "big").exists():  # the first run is writing
        assert first.poll() is None and time.monotonic() < deadline
        time.sleep(0.005)
    code = main(["-q", "replay", str(drives[1]), str(big), "-o", str(res), "--workers", "1"])
    err = capsys.readouterr().err
    assert code == 2
    assert f"pid {first.pid}" in _one_error_line(err)
    first.communicate(timeout=120)
    assert first.returncode == 0
    assert [e["name"] for e in json.loads((res / "fleet.json").read_text())["logs"]] == ["big"]
    assert not (res / "s1").exists()
    assert not (res / ".rollcan-replay.lock").exists()  # released


def test_a_stale_lock_of_a_dead_process_is_taken_over_with_a_warning(drives, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    dead = subprocess.Popen(["true"])
    dead.wait()
    lock = out / ".rollcan-replay.lock"
    holder = {"pid": dead.pid, "host": socket.gethostname(), "since": "yesterday"}
    lock.write_text(json.dumps(holder))
    env_args = ("replay", str(drives[0]), str(drives[1]), "-o", str(out), "--workers", "1")
    argv = [sys.executable, "-m", "rollcan", *env_args]  # not -q: the warning is the point
    env = {**os.environ, "PYTHONPATH": SOURCE}
    done = subprocess.run(argv, capture_output=True, text=True, env=env, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "taking over" in done.stderr and f"pid {dead.pid}" in done.stderr
    assert not lock.exists()


def test_a_lock_of_a_running_process_without_its_flock_is_not_taken(drives, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    holder = {"pid": os.getpid(), "host": socket.gethostname(), "since": "now"}
    (out / ".rollcan-replay.lock").write_text(json.dumps(holder))
    done = rollcan_cmd("replay", str(drives[0]), str(drives[1]), "-o", str(out))
    assert done.returncode == 2
    assert f"pid {os.getpid()}" in _one_error_line(done.stderr)
    assert not (out / "s0").exists()


# --- row 5: no path outside OUT -----------------------------------------------------------


def test_log_names_cannot_write_outside_out_or_over_its_own_files(drives, tmp_path):
    logs = tmp_path / "logs"
    logs.mkdir()
    dots, fleet_json = logs / "...log", logs / "fleet.json.log"
    shutil.copy(drives[0], dots)
    shutil.copy(drives[1], fleet_json)
    out = tmp_path / "runs" / "out"
    done = rollcan_cmd("replay", str(dots), str(fleet_json), "-o", str(out), "--workers", "2")
    assert done.returncode == 0, done.stderr
    assert [p.name for p in (tmp_path / "runs").iterdir()] == ["out"]  # nothing beside OUT
    summary = json.loads((out / "fleet.json").read_text())  # a file, not a log's folder
    for entry in summary["logs"]:
        folder = out / entry["name"]
        assert folder.parent == out and not entry["name"].startswith(".")
        assert json.loads((folder / "summary.json").read_text())["log"] == entry["log"]


def test_a_link_in_out_to_a_folder_outside_it_is_not_followed(drives, tmp_path):
    out, outside = tmp_path / "out", tmp_path / "elsewhere"
    out.mkdir()
    outside.mkdir()
    (out / "s0").symlink_to(outside)
    done = rollcan_cmd("replay", str(drives[0]), str(drives[1]), "-o", str(out), "--workers", "1")
    assert done.returncode == 1  # that log failed, the other went on
    entries = {e["name"]: e for e in json.loads((out / "fleet.json").read_text())["logs"]}
    assert entries["s0"]["status"] == "failed" and "outside" in entries["s0"]["reason"]
    assert entries["s1"]["status"] == "ok"
    assert list(outside.iterdir()) == []


# --- row 13: what a folder gives ----------------------------------------------------------


def test_out_inside_the_input_folder_is_never_read_as_input(drives, tmp_path):
    fd = tmp_path / "fd"
    fd.mkdir()
    shutil.copy(drives[0], fd / "one.log")
    shutil.copy(drives[1], fd / "two.log")
    for _ in range(3):
        done = rollcan_cmd("replay", str(fd), "-o", str(fd / "out"), "--workers", "2")
        assert done.returncode == 0, done.stderr
        logs = json.loads((fd / "out" / "fleet.json").read_text())["logs"]
        assert sorted(e["name"] for e in logs) == ["one", "two"]


def test_a_simulator_folder_gives_its_logs_and_counts_the_rest(tmp_path):
    sim = tmp_path / "sim"
    made = rollcan_cmd("simulate", "straight", "-o", str(sim))
    assert made.returncode == 0, made.stderr
    done = rollcan_cmd("replay", str(sim), "-o", str(tmp_path / "out"), "--workers", "2")
    assert done.returncode == 0, done.stderr
    assert [
        e["name"] for e in json.loads((tmp_path / "out" / "fleet.json").read_text())["logs"]
    ] == ["straight"]
    assert "truth CSV: 1" in done.stdout and "JSON sidecar: 1" in done.stdout


def test_a_can_csv_is_taken_and_other_csvs_are_not(drives, tmp_path):
    from rollcan.offline.fleet import scan

    folder = tmp_path / "logs"
    folder.mkdir()
    with can.LogReader(drives[0]) as reader, can.Logger(folder / "drive.csv") as writer:
        for msg in reader:
            writer.on_message_received(msg)
    (folder / "estimates.csv").write_text("t,E1_vy\n0.0,0.0\n")
    (folder / "table.csv.gz").write_bytes(gzip.compress(b"t,phi\n0.0,0.0\n"))
    (folder / ".tmp-k3j9x2ab-drive.log").write_text("(0.0) can0 0C2#00\n")
    inputs = scan([str(folder)])
    assert inputs.logs == [str(folder / "drive.csv")]
    assert inputs.skipped == {"CSV that is not a CAN log": 2, "hidden file": 1}


# --- row 14: workers capped at the logs ---------------------------------------------------


def test_workers_are_never_more_than_the_logs(drives, tmp_path, monkeypatch, capsys):
    from concurrent.futures import ProcessPoolExecutor

    import rollcan.offline.fleet as fleet

    asked: list[int] = []

    class Counted(ProcessPoolExecutor):
        def __init__(self, max_workers=None, **kwargs) -> None:
            asked.append(max_workers)
            super().__init__(max_workers=max_workers, **kwargs)

    monkeypatch.setattr(fleet, "ProcessPoolExecutor", Counted)
    argv = ["-q", "replay", str(drives[0]), str(drives[1]), "-o", str(tmp_path / "out")]
    assert main([*argv, "--workers", "100"]) == 0
    assert asked == [2]


# --- row 9: a crashed worker --------------------------------------------------------------


def _crashing_replay(real, crash_on: str, once: Path | None = None):
    """`replay` that kills its own worker (SIGKILL) for the log named `crash_on`: always,
    or the first time only (`once`: a marker file)."""

    def crashing(log, *args, **kwargs):
        if Path(log).name == crash_on and (once is None or not once.exists()):
            if once is not None:
                once.write_text("crashed once")
            os.kill(os.getpid(), signal.SIGKILL)
        return real(log, *args, **kwargs)

    return crashing


def _fleet_copies(drives, tmp_path, n: int) -> list[str]:
    folder = tmp_path / "logs"
    folder.mkdir()
    logs = []
    for k in range(n):
        dst = folder / f"d{k}.log"
        shutil.copy(drives[k % len(drives)], dst)
        logs.append(str(dst))
    return logs


def test_only_the_log_that_crashes_its_worker_fails(drives, tmp_path, monkeypatch, capsys):
    import rollcan.offline.fleet as fleet

    monkeypatch.setattr(fleet, "replay", _crashing_replay(fleet.replay, "d1.log"))
    logs = _fleet_copies(drives, tmp_path, 4)
    out = tmp_path / "out"
    assert main(["-q", "replay", *logs, "-o", str(out), "--workers", "2"]) == 1
    entries = {e["name"]: e for e in json.loads((out / "fleet.json").read_text())["logs"]}
    assert {n: e["status"] for n, e in entries.items()} == {
        "d0": "ok",
        "d1": "failed",
        "d2": "ok",
        "d3": "ok",
    }
    assert "died" in entries["d1"]["reason"]


def test_a_worker_killed_once_costs_nothing(drives, tmp_path, monkeypatch, capsys):
    import rollcan.offline.fleet as fleet

    once = tmp_path / "crashed"
    monkeypatch.setattr(fleet, "replay", _crashing_replay(fleet.replay, "d0.log", once))
    logs = _fleet_copies(drives, tmp_path, 3)
    out = tmp_path / "out"
    assert main(["-q", "replay", *logs, "-o", str(out), "--workers", "1"]) == 0
    assert once.exists()
    entries = json.loads((out / "fleet.json").read_text())["logs"]
    assert [e["status"] for e in entries] == ["ok", "ok", "ok"]


# --- row 16: lists, names and suffixes ----------------------------------------------------


def test_a_list_that_is_not_utf8_is_one_line_naming_it(tmp_path):
    listing = tmp_path / "fleet.txt"
    listing.write_bytes("/data/dr\xe9ve.log\n".encode("latin-1"))
    done = rollcan_cmd("replay", f"@{listing}", "-o", str(tmp_path / "out"))
    assert done.returncode == 2
    line = _one_error_line(done.stderr)
    assert str(listing) in line and "line 1" in line


def test_a_list_that_begins_with_a_utf8_bom_is_utf8(drives, tmp_path):
    """Windows editors save "UTF-8" with a byte-order mark: it is no part of the first path."""
    listing = tmp_path / "fleet.txt"
    listing.write_bytes(codecs.BOM_UTF8 + f"{drives[0]}\r\n{drives[1]}\r\n".encode())
    done = rollcan_cmd("replay", f"@{listing}", "-o", str(tmp_path / "out"), "--workers", "1")
    assert done.returncode == 0, done.stderr
    logs = json.loads((tmp_path / "out" / "fleet.json").read_text())["logs"]
    assert [(e["log"], e["status"]) for e in logs] == [(str(d), "ok") for d in drives[:2]]


@pytest.mark.parametrize("kind", ["FIFO", "directory"])
def test_a_list_that_is_not_a_file_is_one_line_saying_what_it_is(tmp_path, kind):
    listing = tmp_path / "fleet.txt"
    if kind == "FIFO":
        os.mkfifo(listing)  # opened for reading, it would wait for a writer for ever
    else:
        listing.mkdir()
    done = rollcan_cmd("replay", f"@{listing}", "-o", str(tmp_path / "out"))
    assert done.returncode == 2
    line = _one_error_line(done.stderr)
    assert line == f"error: {listing}: not a regular file but a {kind}: not a list of logs"


def test_a_fleet_whose_tables_hit_the_file_size_limit_names_the_table(drives, tmp_path):
    """pyarrow's write error names no file (`Error writing bytes to file. Detail: [errno
    27] File too large`); every other output's did."""
    out = tmp_path / "out"
    done = rollcan_cmd(
        "replay", str(drives[0]), str(drives[1]), "-o", str(out), "--workers", "1", fsize=2000
    )
    assert done.returncode == 2
    errors = [line for line in done.stderr.splitlines() if line.startswith("error: ")]
    assert len(errors) == 1 and "File too large" in errors[0], done.stderr
    assert errors[0].endswith(f"'{out / 'fleet.parquet'}'")
    for name in ("s0", "s1"):  # each log's own failure names its file
        assert f"{name}: failed: [Errno 27] File too large: '{out.resolve() / name}/" in done.stderr
    assert not (out / "fleet.json").exists() and not _temporaries(out)


def test_an_at_sign_alone_is_not_the_current_folder(tmp_path):
    done = rollcan_cmd("replay", "@", "-o", str(tmp_path / "out"), cwd=tmp_path)
    assert done.returncode == 2
    line = _one_error_line(done.stderr)
    assert "error: .:" not in line and "@" in line


def test_a_list_s_relative_paths_are_relative_to_its_folder(drives, tmp_path):
    lists = tmp_path / "lists"
    lists.mkdir()
    shutil.copy(drives[0], lists / "near.log")
    (lists / "fleet.txt").write_text("near.log\n")
    elsewhere = tmp_path / "cwd"
    elsewhere.mkdir()
    done = rollcan_cmd("replay", "@../lists/fleet.txt", "-o", "out", cwd=elsewhere)
    assert done.returncode == 0, done.stderr
    assert json.loads((elsewhere / "out" / "fleet.json").read_text())["logs"][0]["status"] == "ok"


def test_an_upper_case_gz_suffix_is_still_gzip(drives, tmp_path):
    upper = tmp_path / "g.log.GZ"
    upper.write_bytes(gzip.compress(drives[0].read_bytes()))
    single = tmp_path / "single"
    done = rollcan_cmd("replay", str(upper), "-o", str(single))
    assert done.returncode == 0, done.stderr
    assert json.loads((single / "summary.json").read_text())["output_log"] == "output.log.gz"
    out = tmp_path / "out"
    done = rollcan_cmd("replay", str(upper), str(drives[1]), "-o", str(out), "--workers", "1")
    assert done.returncode == 0, done.stderr
    names = [e["name"] for e in json.loads((out / "fleet.json").read_text())["logs"]]
    assert names == ["g", "s1"]


def test_outputs_that_record_their_name_record_their_own(drives, tmp_path, capsys):
    """A .trc header names its file, a gzip header its name: the final ones."""
    out = tmp_path / "out"
    assert main(["-q", "replay", str(drives[0]), "-o", str(out), "--output-format", "trc"]) == 0
    header = (out / "output.trc").read_text().split(";---", 1)[0]
    assert str((out / "output.trc").resolve()) in header and ".tmp-" not in header
    compressed = tmp_path / "drive.log.gz"
    compressed.write_bytes(gzip.compress(drives[0].read_bytes()))
    assert main(["-q", "replay", str(compressed), "-o", str(tmp_path / "gz")]) == 0
    head = (tmp_path / "gz" / "output.log.gz").read_bytes()
    assert head[3] & 0x08  # FNAME: the name, zero-ended, after the 10-byte header
    assert head[10 : head.index(b"\0", 10)] == b"output.log"
