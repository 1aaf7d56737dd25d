"""`rollcan replay` of a fleet: local workers, a Dask LocalCluster, and a `dask scheduler`
with two `dask worker` processes on 127.0.0.1, all giving the same fleet.json."""

from __future__ import annotations

import contextlib
import gzip
import json
import os
import shutil
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from rollcan.cli import main
from rollcan.offline.fleet import ENTRY_FILE, config_hash, dask_processes, expand, names
from rollcan.sim.scenarios import write_scenario

ROOT = Path(__file__).parents[2]


@pytest.fixture(scope="module")
def logs(tmp_path_factory, plant_run) -> list[Path]:
    """Two drives (one gzip-compressed, one in a sub-folder) and one log that cannot be read."""
    root = tmp_path_factory.mktemp("fleet-logs")
    fishhook = write_scenario(plant_run("rollover"), root / "sim1", seed=2).log
    straight = write_scenario(plant_run("straight"), root / "sim2", seed=4, fmt="asc").log
    logs = root / "logs"
    (logs / "day2").mkdir(parents=True)
    (logs / "rollover.log.gz").write_bytes(gzip.compress(fishhook.read_bytes()))
    shutil.copy(straight, logs / "day2" / "straight.asc")
    (logs / "broken.blf").write_bytes(b"not a blf file at all")
    return sorted(p for p in logs.rglob("*") if p.is_file())


def fleet(args: list[str], capsys) -> tuple[int, str]:
    code = main(["replay", *args])
    return code, capsys.readouterr().out


def test_a_directory_replays_every_log_and_reports_the_closest_calls(logs, tmp_path, capsys):
    out = tmp_path / "out"
    code, text = fleet([str(logs[0].parent), "-o", str(out), "--workers", "2"], capsys)
    assert code == 1  # one log failed
    assert "3 logs, 1 failed" in text
    summary = json.loads((out / "fleet.json").read_text())
    by_name = {e["name"]: e for e in summary["logs"]}
    assert set(by_name) == {"broken", "rollover", "straight"}
    assert by_name["broken"]["status"] == "failed" and "blf" in by_name["broken"]["reason"]
    roll = by_name["rollover"]
    assert roll["status"] == "ok" and roll["frames_decoded"] > 0 and roll["episodes"]
    episode = max(roll["episodes"], key=lambda e: e["peak_index"])
    assert episode["start"] <= episode["end"] and episode["level"] in ("WARNING", "CRITICAL")
    assert by_name["straight"]["episodes"] == []  # the no-warning case
    # The bulky outputs are the single-log replay's, written by the workers.
    single = tmp_path / "single"
    assert main(["replay", str(logs[-1]), "-o", str(single)]) == 0
    capsys.readouterr()
    estimates = (out / "rollover" / "estimates.csv").read_bytes()
    assert estimates == (single / "estimates.csv").read_bytes()
    table = pq.read_table(out / "fleet.parquet").to_pylist()
    assert [r["name"] for r in table] == [e["name"] for e in summary["logs"]]
    episodes = pq.read_table(out / "episodes.parquet").to_pylist()
    assert episodes[0]["peak_index"] == max(e["peak_index"] for e in episodes)
    report = (out / "fleet.md").read_text()
    assert report.index("rollover") < report.index("broken")  # closest calls first


def test_a_second_run_skips_what_is_done_and_a_new_config_replays_again(logs, tmp_path, capsys):
    out = tmp_path / "out"
    listing = tmp_path / "logs.txt"
    listing.write_text("# the fleet\n" + "\n".join(str(p) for p in logs[1:]) + "\n")
    assert fleet([f"@{listing}", "-o", str(out), "--workers", "1"], capsys)[0] == 0
    first = (out / "fleet.json").read_bytes()
    stamp = (out / "rollover" / "estimates.csv").stat().st_mtime_ns
    assert main(["replay", f"@{listing}", "-o", str(out), "--workers", "1"]) == 0
    said = capsys.readouterr()
    # Each log says it was not replayed, not "ok" as if it had been.
    for name in ("straight", "rollover"):
        assert f"{name}: not replayed, done by an earlier run of this log and config (ok)" in (
            said.err
        )
    assert said.out.startswith("2 logs (2 done before, not replayed), 0 failed")
    assert (out / "fleet.json").read_bytes() == first
    assert (out / "rollover" / "estimates.csv").stat().st_mtime_ns == stamp  # skipped
    (out / "straight" / "estimates.csv").unlink()  # an output gone: that log replays again
    assert main(["replay", f"@{listing}", "-o", str(out), "--workers", "1"]) == 0
    said = capsys.readouterr()
    assert "straight: ok\n" in said.err and "rollover: not replayed" in said.err
    assert (out / "straight" / "estimates.csv").is_file()
    assert (out / "rollover" / "estimates.csv").stat().st_mtime_ns == stamp
    assert (out / "fleet.json").read_bytes() == first
    config = tmp_path / "rollcan.toml"
    config.write_text("rate_hz = 50.0\n")
    assert fleet([f"@{listing}", "-o", str(out), "--config", str(config)], capsys)[0] == 0
    assert (out / "rollover" / "estimates.csv").stat().st_mtime_ns != stamp
    record = json.loads((out / "rollover" / ENTRY_FILE).read_text())
    assert record["config"] == json.loads((out / "fleet.json").read_text())["config"]


def test_an_fsspec_url_is_copied_by_its_worker_and_replays_as_its_file(logs, tmp_path, capsys):
    rollover = logs[-1]
    out = tmp_path / "out"
    code, _ = fleet([rollover.as_uri(), str(rollover), "-o", str(out), "--workers", "1"], capsys)
    assert code == 0
    url, path = json.loads((out / "fleet.json").read_text())["logs"]
    assert (url["name"], url["log"], path["name"]) == ("rollover", rollover.as_uri(), "rollover-2")
    assert url["episodes"] and url["frames_decoded"] > 0
    assert {k: v for k, v in url.items() if k not in ("name", "log")} == {
        k: v for k, v in path.items() if k not in ("name", "log")
    }
    estimates = (out / "rollover" / "estimates.csv").read_bytes()
    assert estimates == (out / "rollover-2" / "estimates.csv").read_bytes()


def test_names_are_unique_and_lists_and_directories_expand(tmp_path) -> None:
    assert names(["a/drive.log", "b/drive.log.gz", "c/drive.asc"]) == [
        "drive",
        "drive-2",
        "drive-3",
    ]
    (tmp_path / "x.log").write_text("")
    (tmp_path / "notes.txt").write_text("")
    assert expand([str(tmp_path)]) == [str(tmp_path / "x.log")]


def _local_summary(logs, tmp_path, capsys) -> bytes:
    """fleet.json of the local workers' run, as written."""
    out = tmp_path / "local"
    fleet([*map(str, logs), "-o", str(out), "--workers", "2"], capsys)
    return (out / "fleet.json").read_bytes()


def _same_fleet(out: Path, local: bytes) -> None:
    """fleet.json byte for byte (every float to the last bit), and its tables."""
    assert (out / "fleet.json").read_bytes() == local
    local_dir = out.parent / "local"
    for table in ("fleet.parquet", "episodes.parquet"):
        assert pq.read_table(out / table).equals(pq.read_table(local_dir / table))


def test_a_dask_local_cluster_gives_the_same_summary_bit_for_bit(logs, tmp_path, capsys):
    from distributed import LocalCluster

    local = _local_summary(logs, tmp_path, capsys)
    with LocalCluster(
        n_workers=2, threads_per_worker=1, host="127.0.0.1", dashboard_address=None
    ) as cluster:
        out = tmp_path / "dask"
        code, _ = fleet(
            [*map(str, logs), "-o", str(out), "--scheduler", cluster.scheduler_address], capsys
        )
    assert code == 1
    _same_fleet(out, local)


@pytest.mark.slow  # a scheduler and two worker processes
def test_a_dask_scheduler_and_two_workers_give_the_same_summary(logs, tmp_path, capsys):
    local = _local_summary(logs, tmp_path, capsys)
    with dask_processes(2) as address:
        out = tmp_path / "cluster"
        code, _ = fleet([*map(str, logs), "-o", str(out), "--scheduler", address], capsys)
    assert code == 1
    _same_fleet(out, local)


@contextlib.contextmanager
def _silent_port() -> Iterator[str]:
    """tcp://127.0.0.1:PORT of a server that accepts every connection and never speaks."""
    server = socket.create_server(("127.0.0.1", 0))
    held: list[socket.socket] = []

    def accept() -> None:
        with contextlib.suppress(OSError):
            while True:
                held.append(server.accept()[0])

    thread = threading.Thread(target=accept, daemon=True)
    thread.start()
    try:
        yield f"tcp://127.0.0.1:{server.getsockname()[1]}"
    finally:
        server.close()
        for conn in held:
            conn.close()


def _replay_on(address: str, logs, out: Path, timeout: str | None) -> tuple[int, str, float]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    env.pop("DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT", None)
    if timeout is not None:
        env["DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT"] = timeout
    command = ["replay", *map(str, logs[1:]), "-o", str(out), "--scheduler", address]
    start = time.monotonic()
    proc = subprocess.run(
        [sys.executable, "-m", "rollcan", *command],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )
    return proc.returncode, proc.stderr, time.monotonic() - start


def test_a_port_that_accepts_and_never_speaks_is_an_error_within_the_timeout(logs, tmp_path):
    """It hung for good: distributed's Client waits for the scheduler's handshake without a
    timeout. Now one line within Dask's connect timeout (here 3 s), and OUT as it was."""
    out = tmp_path / "out"
    out.mkdir()
    (out / "fleet.json").write_text("{}\n")  # a fleet.json of a run before
    with _silent_port() as address:
        code, err, took = _replay_on(address, logs, out, "3s")
    assert code == 2, err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert f"error: the Dask scheduler at {address} did not answer within 3 s" in err
    assert "DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT" in err
    assert took < 20.0
    assert (out / "fleet.json").read_text() == "{}\n"
    assert sorted(p.name for p in out.iterdir()) == ["fleet.json"]  # and no log begun


@pytest.mark.slow  # Dask's default connect timeout: 30 s
def test_a_silent_port_is_an_error_within_dasks_default_connect_timeout(logs, tmp_path):
    with _silent_port() as address:
        code, err, took = _replay_on(address, logs, tmp_path / "out", None)
    assert code == 2, err
    assert "did not answer within 30 s" in err
    assert took < 60.0


def test_a_refused_port_is_one_line(logs, tmp_path):
    with socket.create_server(("127.0.0.1", 0)) as s:
        address = f"tcp://127.0.0.1:{s.getsockname()[1]}"
    code, err, took = _replay_on(address, logs, tmp_path / "out", "2s")
    assert code == 2, err
    assert err.count("\n") == 1 and f"error: cannot reach the Dask scheduler at {address}" in err
    assert took < 20.0


def test_a_missing_extra_is_one_line_naming_it() -> None:
    from rollcan.offline.fleet import FleetError, needs

    with pytest.raises(FleetError, match=r"no_such_module.*pip install 'rollcan\[fleet\]'"):
        needs("no_such_module")


def test_the_config_key_leaves_out_where_a_daemon_would_write(tmp_path, monkeypatch) -> None:
    """The stats and state files' default places (from the environment) are no replay's
    output: another login session must not replay a done fleet again."""
    monkeypatch.setenv("XDG_RUNTIME_DIR", str(tmp_path / "a"))
    first = config_hash(None)
    monkeypatch.setenv("XDG_RUNTIME_DIR", str(tmp_path / "b"))
    monkeypatch.setenv("STATE_DIRECTORY", str(tmp_path / "state"))
    assert config_hash(None) == first
    config = tmp_path / "rollcan.toml"
    config.write_text("rate_hz = 50.0\n")
    assert config_hash(str(config)) != first  # what the outputs depend on still counts
