"""Nothing lost, nothing overwritten: the files rollcan writes and reads back.

Real files, FIFOs and symlinks; the CLI as a process where the behaviour is the CLI's.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import resource
import signal
import stat
import subprocess
import sys
import threading
import time
from pathlib import Path

import can
import pytest

from rollcan.estimation import EstimatorBank
from rollcan.gateway.adapted_state import StateFile, load_state, save_state, vehicle_key
from rollcan.gateway.config import GatewayConfig, with_bus
from rollcan.gateway.counts import Counts
from rollcan.gateway.daemon import Daemon
from rollcan.gateway.notify import SystemdNotifier
from rollcan.gateway.stats import DaemonStats
from rollcan.vehicle import VehicleParams
from tests.gateway.scenario import left_turn, synthesise
from tests.gateway.test_cli_run import _start, _wait_for

ROOT = Path(__file__).parents[2]
SECRET = "do not touch\n"


def _victim(tmp_path: Path, name: str = "victim") -> Path:
    """A 0600 file outside rollcan's folders that a planted symlink points at."""
    victim = tmp_path / "elsewhere" / name
    victim.parent.mkdir(exist_ok=True)
    victim.write_text(SECRET)
    victim.chmod(0o600)
    return victim


def _untouched(victim: Path) -> bool:
    return victim.read_text() == SECRET and stat.S_IMODE(victim.stat().st_mode) == 0o600


def _rollcan(*args: str, timeout: float = 60.0, **kwargs) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "rollcan", *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout,
        **kwargs,
    )


def _regular(path: Path, mode: int) -> bool:
    st = os.lstat(path)
    return stat.S_ISREG(st.st_mode) and stat.S_IMODE(st.st_mode) == mode


def _learnt_state() -> dict:
    return {
        "gyro_bias": 0.0035,
        "gyro_bias_var": 1e-8,
        "accel_bias": 0.04,
        "accel_bias_var": 0.003,
        "roll": {
            "sums": [1.0, 0.1, 0.2, 2.0, 0.3, 3.0, 0.5, 0.6, 0.7, 9.0, 5000.0],
            "dt": 0.01,
        },
    }


def _refused(path: Path) -> list[Path]:
    return sorted(path.parent.glob(f"{path.name}.refused-*"))


# --- row 6: written by temporary file and rename, never through a symlink ---------------


def test_stats_and_prometheus_files_are_not_written_through_planted_symlinks(tmp_path):
    stats_file, prom_file = tmp_path / "stats.json", tmp_path / "rollcan.prom"
    victims = [_victim(tmp_path, f"v{i}") for i in range(3)]
    # The old names of the temporary files, and the stats file itself, planted as symlinks.
    (tmp_path / f".stats.json.{os.getpid()}.tmp").symlink_to(victims[0])
    (tmp_path / f".rollcan.prom.{os.getpid()}.tmp").symlink_to(victims[1])
    stats_file.symlink_to(victims[2])
    stats = DaemonStats(stats_file, prom_file, health_interval=1.0)
    stats.write(
        stats.build("running", Counts(received=7), Counts(), 1.0, 1.0, stale=[], bus_up=True)
    )
    assert all(_untouched(v) for v in victims)
    assert _regular(stats_file, 0o644) and _regular(prom_file, 0o644)
    assert json.loads(stats_file.read_text())["counts"]["received"] == 7
    # nothing left behind but the planted links
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".")) == [
        f".rollcan.prom.{os.getpid()}.tmp",
        f".stats.json.{os.getpid()}.tmp",
    ]


def test_systemd_install_does_not_write_through_planted_symlinks(tmp_path):
    root = tmp_path / "root"
    unit_dir, network_dir = root / "etc/systemd/system", root / "etc/systemd/network"
    unit_dir.mkdir(parents=True)
    network_dir.mkdir(parents=True)
    victims = [_victim(tmp_path, f"v{i}") for i in range(3)]
    (unit_dir / ".rollcan.service.tmp").symlink_to(victims[0])
    (network_dir / ".80-can0.network.tmp").symlink_to(victims[1])
    (unit_dir / "rollcan.service").symlink_to(victims[2])  # the unit itself: replaced
    done = _rollcan("systemd-install", "--root", str(root))
    assert done.returncode == 0, done.stderr
    assert all(_untouched(v) for v in victims)
    unit = unit_dir / "rollcan.service"
    assert _regular(unit, 0o644) and "ExecStart=" in unit.read_text()
    assert _regular(network_dir / "80-can0.network", 0o644)
    assert _regular(root / "etc/rollcan/rollcan.toml", 0o644)


def test_state_and_vehicle_files_replace_a_symlink_instead_of_writing_through_it(tmp_path):
    vehicle = VehicleParams()
    state_file = tmp_path / "adapted.toml"
    state_victim = _victim(tmp_path, "state")
    state_file.symlink_to(state_victim)
    assert save_state(state_file, _learnt_state(), vehicle)
    assert _untouched(state_victim) and _regular(state_file, 0o600)
    assert load_state(state_file, vehicle)["gyro_bias"] == 0.0035

    sheet = ROOT / "rollcan/data/vehicles/vw-vanagon.spec.toml"
    out, victim = tmp_path / "car.toml", _victim(tmp_path, "car")
    out.symlink_to(victim)
    done = _rollcan("vehicle-from-spec", str(sheet), "-o", str(out))
    assert done.returncode == 0, done.stderr
    assert _untouched(victim) and _regular(out, 0o644)
    assert "derived from" in out.read_text()


# --- row 7: what rollcan reads back is a regular file under a size cap -------------------


def _gateway_toml(tmp_path: Path, state: str) -> Path:
    config = tmp_path / "gw.toml"
    config.write_text(f'state_file = "{state}"\nstats_file = false\nhealth_interval = 0.2\n')
    return config


def test_the_daemon_with_a_fifo_state_file_starts_without_it_and_stops_on_sigterm(tmp_path):
    fifo = tmp_path / "adapted.toml"
    os.mkfifo(fifo)
    proc, sock = _start(tmp_path, "--config", str(_gateway_toml(tmp_path, fifo.name)))
    try:
        _wait_for(sock, "READY=1", timeout=30.0)
        proc.send_signal(signal.SIGTERM)
        status = proc.wait(10)
    finally:
        proc.kill()
        sock.close()
    stderr = proc.stderr.read()
    assert status == 0, stderr
    refusal = [line for line in stderr.splitlines() if "adapted state" in line and "FIFO" in line]
    assert len(refusal) == 1, stderr
    assert str(fifo) in refusal[0] and "not a regular file" in refusal[0]
    # the FIFO is kept aside, the state learnt in this run saved in its place
    (aside,) = _refused(fifo)
    assert stat.S_ISFIFO(os.lstat(aside).st_mode)
    assert _regular(fifo, 0o600) and "[biases]" in fifo.read_text()


def _log(tmp_path: Path, config: GatewayConfig, seconds: float = 2.0) -> Path:
    path = tmp_path / "drive.log"
    with can.Logger(path) as writer:
        for msg in synthesise(config, left_turn, seconds):
            writer.on_message_received(msg)
    return path


def _two_gigabytes() -> None:  # today's code read /dev/zero until a MemoryError
    resource.setrlimit(resource.RLIMIT_AS, (2 << 30, 2 << 30))


@pytest.mark.parametrize("kind", ["dev-zero", "fifo", "huge"])
def test_replay_refuses_a_state_file_that_is_not_a_small_regular_file(
    tmp_path, project_config, kind
):
    log = _log(tmp_path, project_config)
    state = tmp_path / "adapted.toml"
    if kind == "dev-zero":
        state.symlink_to("/dev/zero")
    elif kind == "fifo":
        os.mkfifo(state)
    else:
        with state.open("wb") as f:  # sparse: 64 MiB of nothing, no disk
            f.truncate(64 << 20)
    started = time.monotonic()
    done = _rollcan(
        "replay", str(log), "-o", str(tmp_path / "out"), "--state", str(state),
        timeout=60.0, preexec_fn=_two_gigabytes,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert time.monotonic() - started < 30.0
    lines = [line for line in done.stderr.splitlines() if str(state) in line]
    assert len(lines) == 1, done.stderr
    reason = "larger than" if kind == "huge" else "not a regular file"
    assert reason in lines[0]
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["roll_model"]["state_loaded"] is False
    assert summary["roll_model"]["state_saved"] is True
    assert len(_refused(state)) == 1 and _regular(state, 0o600)


@pytest.mark.parametrize("kind", ["fifo", "dev-zero", "huge"])
def test_status_refuses_a_stats_file_that_is_not_a_small_regular_file(tmp_path, kind):
    path = tmp_path / "stats.json"
    if kind == "fifo":
        os.mkfifo(path)
    elif kind == "dev-zero":
        path.symlink_to("/dev/zero")
    else:
        with path.open("wb") as f:
            f.truncate(64 << 20)
    done = _rollcan("status", str(path), timeout=30.0, preexec_fn=_two_gigabytes)
    assert done.returncode == 2
    assert done.stderr.count("\n") == 1 and str(path) in done.stderr
    assert ("larger than" if kind == "huge" else "not a regular file") in done.stderr
    assert "internal error" not in done.stderr


# --- row 8: a restored state within the plausibility limits ------------------------------


def test_restoring_implausible_biases_is_refused_in_one_line():
    bank = EstimatorBank(VehicleParams())
    for key, value in (("gyro_bias", 3.0), ("accel_bias", 40.0), ("gyro_bias", -0.06)):
        state = {**_learnt_state(), key: value}
        with pytest.raises(ValueError, match=key) as refused:
            bank.restore_adaptation(state)
        assert "\n" not in str(refused.value)
    assert bank.e5.kf.x[2] == 0.0  # nothing of a refused state was taken
    # a worn but real sensor: 2 deg/s, 0.8 m/s^2
    bank.restore_adaptation({**_learnt_state(), "gyro_bias": 0.035, "accel_bias": 0.8})
    assert bank.e5.kf.x[2] == 0.035


def test_replay_with_an_implausible_state_file_estimates_as_without_one(tmp_path, project_config):
    from rollcan.offline.replay import replay

    log = _log(tmp_path, project_config, 3.0)
    state = tmp_path / "adapted.toml"
    bad = {**_learnt_state(), "gyro_bias": 3.0, "accel_bias": 40.0}
    save_state(state, bad, project_config.vehicle)
    text = state.read_text()
    peaks = {"bad": 0.0, "none": 0.0}

    def peak(name: str):
        def on_step(result) -> None:
            peaks[name] = max(peaks[name], abs(result.states.phi))

        return on_step

    with_bad = replay(log, tmp_path / "bad", project_config, None, peak("bad"), state_file=state)
    replay(log, tmp_path / "none", project_config, None, peak("none"))
    assert with_bad.roll_model["state_loaded"] is False
    assert 0.0 < peaks["bad"] == pytest.approx(peaks["none"])
    (aside,) = _refused(state)
    assert aside.read_text() == text  # the refused file kept as it was


# --- row 12: status on a file that does not describe a running daemon --------------------


def _stats(tmp_path: Path, **changes) -> Path:
    path = tmp_path / "stats.json"
    stats = DaemonStats(path, health_interval=1.0)
    data = stats.build("running", Counts(received=3), Counts(), 1.0, 9.0, stale=[], bus_up=True)
    stats.write({**data, **changes})
    return path


def test_status_of_a_file_written_in_the_future_is_not_running(tmp_path):
    path = _stats(tmp_path, time=time.time() + 3600)
    done = _rollcan("status", str(path))
    assert done.returncode == 3, done.stdout + done.stderr
    assert "in the future" in done.stdout
    assert " ago" not in done.stdout.splitlines()[0]


def test_status_of_a_running_file_whose_pid_is_gone_is_not_running(tmp_path):
    gone = subprocess.Popen(["true"])
    gone.wait()
    path = _stats(tmp_path, pid=gone.pid)
    done = _rollcan("status", str(path))
    assert done.returncode == 3, done.stdout + done.stderr
    assert f"pid {gone.pid} is not running" in done.stdout
    alive = _rollcan("status", str(_stats(tmp_path)))  # this test's own pid: alive
    assert alive.returncode == 0, alive.stdout + alive.stderr


@pytest.mark.parametrize(
    ("change", "what"),
    [
        ({"version": "1"}, "version"),
        ({"counts": []}, "counts"),
        ({"bus": None}, "bus"),
        ({"last_step": {"phi": "x"}}, "last_step"),
        ({"time": "soon"}, "time"),
    ],
)
def test_status_of_a_malformed_file_says_what_is_wrong(tmp_path, change, what):
    path = tmp_path / "stats.json"
    data = json.loads(_stats(tmp_path).read_text()) | change
    if change == {"bus": None}:
        del data["bus"]
    path.write_text(json.dumps(data))
    done = _rollcan("status", str(path))
    assert done.returncode == 2
    assert done.stderr.count("\n") == 1, done.stderr
    assert done.stderr.startswith(f"error: {path}: not a rollcan stats file")
    assert what in done.stderr and "internal error" not in done.stderr


# --- row 16: a state file of another vehicle -----------------------------------------------


def test_another_vehicles_state_says_what_differs(tmp_path, caplog):
    vehicle = VehicleParams()
    other = dataclasses.replace(vehicle, h_s=vehicle.h_s + 0.1)  # same name, other car
    assert other.name == vehicle.name
    path = tmp_path / "adapted.toml"
    save_state(path, _learnt_state(), vehicle)
    with caplog.at_level(logging.WARNING):
        assert load_state(path, other) is None
    (line,) = [r.getMessage() for r in caplog.records]
    assert vehicle_key(vehicle) in line and vehicle_key(other) in line


def test_a_refused_state_file_is_kept_not_overwritten_at_stop(project_config, channel, tmp_path):
    path = tmp_path / "adapted.toml"
    other = dataclasses.replace(project_config.vehicle, h_s=project_config.vehicle.h_s + 0.1)
    save_state(path, _learnt_state(), other)
    text = path.read_text()
    config = dataclasses.replace(with_bus(project_config, channel=channel), state_file=path)
    daemon = Daemon(config, notifier=SystemdNotifier({}))
    thread = threading.Thread(target=daemon.run)
    thread.start()
    try:
        assert daemon.running.wait(10.0)
        assert daemon.gateway.bank.e5.kf.x[2] == 0.0  # not the other car's bias
    finally:
        daemon.stop()
        thread.join(10.0)
    (aside,) = _refused(path)
    assert aside.read_text() == text
    assert load_state(path, project_config.vehicle) is not None  # this car's, saved at stop


def test_a_directory_as_state_file_is_refused_and_left_alone(tmp_path, caplog):
    folder = tmp_path / "adapted.toml"
    folder.mkdir()
    (folder / "mine").write_text("x")
    bank = EstimatorBank(VehicleParams())
    state = StateFile(folder, VehicleParams())
    with caplog.at_level(logging.WARNING):
        assert not state.load_into(bank.restore_adaptation)
    (line,) = [r.getMessage() for r in caplog.records]
    assert "not a regular file but a directory" in line and "does not save" in line
    assert not state.save(bank.adaptation_state())
    assert (folder / "mine").read_text() == "x" and not _refused(folder)
