"""With no config, `rollcan run`, `rollcan monitor` and `rollcan status` in separate
processes find each other: python-can's udp_multicast bus on this host, the stats file in
the user's runtime folder. Real processes, a real bus."""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import sys
import tomllib
from pathlib import Path

import can
import pytest

from rollcan.gateway.buslink import bus_kwargs, open_can_bus
from rollcan.gateway.config import default_config
from tests.gateway.test_cli_run import _wait_for


def _multicast_here() -> str | None:
    """Why this host cannot carry udp_multicast (no multicast route), or None."""
    bus = default_config().bus
    try:
        open_can_bus(bus.interface, bus.channel, **bus_kwargs(bus)).shutdown()
    except can.CanInitializationError as exc:
        return str(exc)
    return None


def _rollcan(env: dict[str, str], *args: str, timeout: float = 120.0):
    return subprocess.run(
        [sys.executable, "-m", "rollcan", *args],
        cwd=env["HOME"],
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def test_the_default_bus_keeps_its_frames_on_this_host() -> None:
    bus_config = default_config().bus
    assert bus_kwargs(bus_config) == {"hop_limit": 0}
    if why := _multicast_here():
        pytest.skip(why)
    bus = open_can_bus(bus_config.interface, bus_config.channel, **bus_kwargs(bus_config))
    try:
        sock = bus._multicast._socket  # python-can's socket: its TTL is what leaves the host
        assert sock.getsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL) == 0
    finally:
        bus.shutdown()


def test_run_monitor_and_status_with_no_config_find_each_other(tmp_path: Path) -> None:
    if why := _multicast_here():
        pytest.skip(why)
    home = tmp_path / "home"
    home.mkdir()
    runtime = tmp_path / "xdg"
    runtime.mkdir(mode=0o700)
    env = {k: v for k, v in os.environ.items() if not k.startswith(("CAN_", "RUNTIME_"))}
    notify = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    notify.bind(str(tmp_path / "notify"))  # READY=1: the daemon is stepping
    env |= {"HOME": str(home), "XDG_RUNTIME_DIR": str(runtime)}
    env["NOTIFY_SOCKET"] = str(tmp_path / "notify")
    daemon = subprocess.Popen(
        [sys.executable, "-m", "rollcan", "run"],
        cwd=home,
        env=env,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        _wait_for(notify, "READY=1", timeout=120.0)
        # --once returns at the first full view; the long --duration only bounds a failure.
        monitor = _rollcan(env, "monitor", "--once", "--duration", "60")
        assert monitor.returncode == 0, monitor.stdout + monitor.stderr
        assert "ROLLCAN_STATE" in monitor.stdout and "ROLLCAN_WARNING" in monitor.stdout
        running = _rollcan(env, "status", "--json")
        assert running.returncode == 0, running.stdout + running.stderr
        stats = json.loads(running.stdout)
        assert (stats["pid"], stats["state"]) == (daemon.pid, "running")
        assert stats["bus"]["interface"] == "udp_multicast"
        daemon.send_signal(signal.SIGTERM)
        assert daemon.wait(60) == 0
    finally:
        daemon.kill()
        notify.close()
    log = daemon.stderr.read()
    stopped = _rollcan(env, "status", "--json")
    assert stopped.returncode == 3, stopped.stdout + stopped.stderr  # 3: not running
    stats = json.loads(stopped.stdout)
    assert (stats["pid"], stats["state"]) == (daemon.pid, "stopped")
    assert stats["counts"]["steps"] > 0 and stats["counts"]["sent"] > 0, log
    assert (runtime / "rollcan" / "stats.json").is_file()
    assert f"{stats['counts']['steps']} steps" in log  # the stop line: the same totals


def test_what_the_default_bus_needs_is_a_dependency_of_rollcan() -> None:
    """python-can packs udp_multicast's frames with msgpack but does not require it (here
    the fleet extra's Dask brings it): rollcan must, or a wheel alone cannot open its bus."""
    pyproject = tomllib.loads((Path(__file__).parents[2] / "pyproject.toml").read_text())
    names = {
        re.split(r"[<>=~!;\[ ]", r, maxsplit=1)[0] for r in pyproject["project"]["dependencies"]
    }
    assert "msgpack" in names
