"""The daemon's stats file and Prometheus text, written by a real daemon on a virtual bus."""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import tempfile
import threading
import time
from collections import Counter
from pathlib import Path

import can
import pytest
from prometheus_client.parser import text_string_to_metric_families

from rollcan.cli import main
from rollcan.files import write_atomic
from rollcan.gateway.config import GatewayConfig, config_from_dict, with_bus
from rollcan.gateway.counts import Counts, Reject
from rollcan.gateway.daemon import Daemon
from rollcan.gateway.notify import SystemdNotifier
from rollcan.gateway.stats import DaemonStats, default_stats_path, format_status, read_stats
from rollcan.vehicle import ConfigError
from tests.gateway.scenario import left_turn, synthesise


def _wait_for(path: Path, condition, timeout: float = 10.0) -> dict:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if path.exists() and condition(stats := read_stats(path)):
            return stats
        time.sleep(0.05)
    raise AssertionError(f"{path}: condition not met in {timeout} s")


def _samples(text: str) -> dict[tuple[str, tuple], float]:
    return {
        (s.name, tuple(sorted(s.labels.items()))): s.value
        for family in text_string_to_metric_families(text)
        for s in family.samples
    }


def test_daemon_writes_its_stats_while_running_and_at_stop(
    project_config: GatewayConfig, channel: str, tmp_path: Path, caplog
) -> None:
    stats_file, prom_file = tmp_path / "stats.json", tmp_path / "rollcan.prom"
    config = dataclasses.replace(
        with_bus(project_config, channel=channel),
        health_interval=0.2,
        stats_file=stats_file,
        prometheus_file=prom_file,
        # Inputs fresh for longer than a write interval: the first write after the last
        # frame (up to 0.2 s and a loaded machine's stall later) still sees them valid.
        inputs=tuple(dataclasses.replace(m, timeout=0.5) for m in project_config.inputs),
    )
    log = synthesise(config, left_turn, 2.0)
    daemon = Daemon(config, notifier=SystemdNotifier({}))
    thread = threading.Thread(target=daemon.run)
    caplog.set_level(logging.INFO, logger="rollcan.gateway.daemon")
    thread.start()
    try:
        first = _wait_for(stats_file, lambda s: s["state"] == "running")
        assert first["counts"]["received"] == 0 and first["bus"]["interface"] == "virtual"
        with can.Bus(interface="virtual", channel=channel) as bus:
            for msg in can.MessageSync(log, timestamps=True):
                bus.send(msg)
        # A write after the last frame was decoded, while the inputs are still fresh.
        live = _wait_for(stats_file, lambda s: s["counts"]["decoded"] == len(log))
        assert live["state"] == "running" and live["pid"] > 0
        assert live["rates"]["steps"] > 50  # /s, of 100 Hz
        assert live["counts"]["rejected"] == {} and live["counts"]["steps"] > 150
        assert live["last_step"]["phi"] > 0.01  # rad: a left turn rolls right side down
        assert live["last_step"]["phi_source"] != "NONE" and live["last_step"]["valid"]["phi"]
        assert live["writes"] > first["writes"]
        assert main(["status", str(stats_file)]) == 0
        mapped = {m.name for m in config.inputs}
        _wait_for(stats_file, lambda s: set(s["stale"]) == mapped)  # silent since the log
    finally:
        daemon.stop()
        thread.join(5.0)
    assert not thread.is_alive()
    final = read_stats(stats_file)
    assert final["state"] == "stopped"
    assert final["counts"]["received"] == final["counts"]["decoded"] == len(log)
    # Every step's three frames (state, warning, road) were sent, or skipped while the bus
    # was still opening.
    c = final["counts"]
    assert c["sent"] + c["send_skipped"] == 3 * c["steps"] and c["sent"] > 300
    assert set(final["stale"]) == mapped
    summary = [r.getMessage() for r in caplog.records if r.getMessage().startswith("stopped")]
    assert summary and f"{len(log)} frames received ({len(log)} decoded" in summary[0]

    samples = _samples(prom_file.read_text())
    assert samples[("rollcan_decoded_total", ())] == len(log)
    assert samples[("rollcan_steps_total", ())] == final["counts"]["steps"]
    assert samples[("rollcan_rejected_total", (("reason", "crc"),))] == 0
    assert samples[("rollcan_up", ())] == 0
    assert samples[("rollcan_input_stale", (("input", "roll_rate"),))] == 1
    per_message = {
        k[1][0][1]: v for k, v in samples.items() if k[0] == "rollcan_decoded_by_message_total"
    }
    assert per_message == final["counts"]["decoded_by_message"]
    assert not list(tmp_path.glob(".*.tmp")), "a temporary file was left behind"


def test_a_counts_copy_is_independent_of_the_running_counts() -> None:
    counts = Counts(received=7, steps=3)
    counts.rejected[Reject.CRC] = 2
    counts.signal_rejected[("ay_m", Reject.RANGE)] = 1
    snapshot = counts.copy()
    assert snapshot == counts
    for f in dataclasses.fields(Counts):  # every Counter is a copy of its own
        value = getattr(counts, f.name)
        if isinstance(value, Counter):
            value["later"] += 1
    counts.received += 1
    assert snapshot.received == 7 and snapshot.rejected == {Reject.CRC: 2}
    assert all(
        "later" not in getattr(snapshot, f.name)
        for f in dataclasses.fields(Counts)
        if isinstance(getattr(snapshot, f.name), Counter)
    )


def test_counters_with_labels_in_prometheus_text(tmp_path: Path) -> None:
    counts = Counts(received=7, decoded=5)
    counts.rejected[Reject.CRC] = 2
    counts.signal_rejected[("ay_m", Reject.RANGE)] = 3
    counts.counter_jumps["STEERING"] = 4
    counts.ignored_mux["IMU_MUX"] = 6
    stats = DaemonStats(tmp_path / "s.json", tmp_path / "p.prom", inputs=["ay_m"])
    data = stats.build("running", counts, Counts(), 1.0, 5.0, stale=["ay_m"], bus_up=True)
    stats.write(data)
    samples = _samples((tmp_path / "p.prom").read_text())
    assert samples[("rollcan_rejected_total", (("reason", "crc"),))] == 2
    assert samples[("rollcan_rejected_total", (("reason", "dlc"),))] == 0
    key = ("rollcan_signal_rejected_total", (("input", "ay_m"), ("reason", "range")))
    assert samples[key] == 3
    assert samples[("rollcan_counter_jumps_total", (("message", "STEERING"),))] == 4
    assert samples[("rollcan_ignored_mux_total", (("message", "IMU_MUX"),))] == 6
    assert read_stats(tmp_path / "s.json")["counts"]["signal_rejected"] == {"ay_m": {"range": 3}}
    assert (tmp_path / "s.json").stat().st_mode & 0o777 == 0o644
    status = format_status(read_stats(tmp_path / "s.json"))
    assert "counter jumps STEERING=4  other mux values IMU_MUX=6" in status


def test_a_reader_never_sees_a_half_written_file(tmp_path: Path) -> None:
    path = tmp_path / "stats.json"
    write_atomic(path, json.dumps({"n": 0}))
    stop = threading.Event()
    bad: list[str] = []

    def read() -> None:
        while not stop.is_set():
            text = path.read_text()
            try:
                json.loads(text)
            except ValueError:
                bad.append(text)

    reader = threading.Thread(target=read)
    reader.start()
    big = "x" * 200_000  # several write() calls each: a plain rewrite would be seen torn
    for n in range(300):
        write_atomic(path, json.dumps({"n": n, "pad": big}))
    stop.set()
    reader.join()
    assert not bad
    assert json.loads(path.read_text())["n"] == 299


def test_a_write_failure_is_logged_once_and_not_raised(tmp_path: Path, caplog) -> None:
    stats = DaemonStats(tmp_path / "missing" / "stats.json")
    for _ in range(3):
        stats.write(stats.build("running", Counts(), Counts(), 1.0, 1.0, stale=[], bus_up=False))
    warnings = [r for r in caplog.records if "cannot write" in r.getMessage()]
    assert len(warnings) == 1


def test_stats_file_config_key(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.delenv("RUNTIME_DIRECTORY", raising=False)
    monkeypatch.setenv("XDG_RUNTIME_DIR", str(tmp_path / "xdg"))
    own = tmp_path / "xdg" / "rollcan" / "stats.json"
    assert config_from_dict({}, "t", tmp_path).stats_file == own
    monkeypatch.delenv("XDG_RUNTIME_DIR")
    own = Path(tempfile.gettempdir()) / f"rollcan-{os.getuid()}" / "stats.json"
    assert config_from_dict({}, "t", tmp_path).stats_file == own
    monkeypatch.setenv("RUNTIME_DIRECTORY", "/run/rollcan")
    assert config_from_dict({}, "t", tmp_path).stats_file == Path("/run/rollcan/stats.json")
    assert config_from_dict({"stats_file": False}, "t", tmp_path).stats_file is None
    config = config_from_dict(
        {"stats_file": "s.json", "prometheus_file": "/x/r.prom"}, "t", tmp_path
    )
    assert (config.stats_file, config.prometheus_file) == (tmp_path / "s.json", Path("/x/r.prom"))
    with pytest.raises(ConfigError, match="stats_file = 3: must be a file path or false"):
        config_from_dict({"stats_file": 3}, "t", tmp_path)


def test_the_default_stats_file_is_in_a_folder_of_the_users_alone(
    tmp_path: Path, monkeypatch, capsys, caplog
) -> None:
    """No stats_file: the daemon makes $XDG_RUNTIME_DIR/rollcan (0700) and writes there;
    `rollcan status` with no file finds it. A folder there open to others is refused."""
    monkeypatch.setenv("XDG_RUNTIME_DIR", str(tmp_path))
    stats = DaemonStats(default_stats_path(), health_interval=60.0)
    stats.write(stats.build("running", Counts(sent=7), Counts(), 1.0, 1.0, stale=[], bus_up=True))
    folder = tmp_path / "rollcan"
    assert folder.stat().st_mode & 0o777 == 0o700
    assert main(["status", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["counts"]["sent"] == 7
    assert main(["status"]) == 0
    assert capsys.readouterr().out.endswith(f"file      {folder / 'stats.json'}\n")

    monkeypatch.setenv("XDG_RUNTIME_DIR", str(tmp_path / "shared"))
    (tmp_path / "shared" / "rollcan").mkdir(parents=True)
    (tmp_path / "shared" / "rollcan").chmod(0o777)
    refused = DaemonStats(default_stats_path())
    refused.write(refused.build("running", Counts(), Counts(), 1.0, 1.0, stale=[], bus_up=True))
    assert not (tmp_path / "shared" / "rollcan" / "stats.json").exists()
    assert any("not this user's own folder" in r.getMessage() for r in caplog.records)
    assert main(["status"]) == 2
    err = capsys.readouterr().err
    assert f"no stats file {tmp_path / 'shared' / 'rollcan' / 'stats.json'} or " in err
    assert "/run/rollcan/stats.json" in err

    # a symlink planted where the folder goes (to a folder of ours, even): refused too
    (tmp_path / "planted").mkdir()
    (tmp_path / "ours").mkdir(mode=0o700)
    (tmp_path / "planted" / "rollcan").symlink_to(tmp_path / "ours")
    monkeypatch.setenv("XDG_RUNTIME_DIR", str(tmp_path / "planted"))
    linked = DaemonStats(default_stats_path())
    linked.write(linked.build("running", Counts(), Counts(), 1.0, 1.0, stale=[], bus_up=True))
    assert not (tmp_path / "ours" / "stats.json").exists()
    assert any("rollcan: a symlink" in r.getMessage() for r in caplog.records)


def test_status_without_a_file_says_where_it_looked(tmp_path: Path, capsys) -> None:
    assert main(["status", str(tmp_path / "none.json")]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: no stats file {tmp_path / 'none.json'}: is rollcan running?")
    assert err.count("\n") == 1


def test_status_json_and_a_stale_file(tmp_path: Path, capsys) -> None:
    stats = DaemonStats(tmp_path / "stats.json", health_interval=1.0)
    data = stats.build("running", Counts(received=3), Counts(), 1.0, 9.0, stale=[], bus_up=True)
    data["time"] -= 3600  # the daemon died an hour ago without writing "stopped"
    stats.write(data)
    assert main(["status", "--json", str(tmp_path / "stats.json")]) == 3
    assert json.loads(capsys.readouterr().out)["counts"]["received"] == 3
    assert main(["status", str(tmp_path / "stats.json")]) == 3
    assert "is it still running?" in capsys.readouterr().out
