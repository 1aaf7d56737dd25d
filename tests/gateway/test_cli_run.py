"""`python -m rollcan run` as a process: notify, SIGTERM, SIGINT and SIGHUP."""

from __future__ import annotations

import errno
import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).parents[2]


def _start(tmp_path: Path, *args: str, watchdog_usec: int = 200_000):
    path = str(tmp_path / "notify")
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(path)
    env = {**os.environ, "NOTIFY_SOCKET": path, "WATCHDOG_USEC": str(watchdog_usec)}
    env.pop("WATCHDOG_PID", None)
    channel = f"cli-{os.getpid()}"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "rollcan",
            "run",
            "--interface",
            "virtual",
            "--channel",
            channel,
            *args,
        ],
        cwd=ROOT,
        env=env,
        stderr=subprocess.PIPE,
        text=True,
    )
    return proc, sock


def _wait_for(sock: socket.socket, prefix: str, timeout: float = 30.0) -> list[str]:
    seen = []
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        sock.settimeout(max(deadline - time.monotonic(), 0.01))
        try:
            message = sock.recv(4096).decode()
        except TimeoutError:
            break
        seen.append(message)
        if message.startswith(prefix):
            return seen
    raise AssertionError(f"no {prefix!r} within {timeout} s; got {seen}")


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_signal_ends_the_daemon_within_one_step(tmp_path, signum) -> None:
    proc, sock = _start(tmp_path)
    try:
        _wait_for(sock, "READY=1")
        seen = _wait_for(sock, "WATCHDOG=1", timeout=2.0)
        assert "WATCHDOG=1" in seen
        start = time.monotonic()
        proc.send_signal(signum)
        _wait_for(sock, "STOPPING=1", timeout=5.0)
        stopping = time.monotonic() - start
        status = proc.wait(10)
        exited = time.monotonic() - start
    finally:
        proc.kill()
        sock.close()
    stderr = proc.stderr.read()
    assert status == 0, stderr
    # The loop ends at the next step (10 ms), the link thread at once (it waits on an
    # Event); the process then unloads numpy and scipy. The promise: gone within 1 s of
    # the signal, with status 0 (tests/vm sizes its own bound to the emulated guest).
    print(f"signal {signum!r}: STOPPING=1 after {stopping:.3f} s, exited after {exited:.3f} s")
    assert stopping < 0.5, stopping
    assert exited < 1.0, exited
    assert "rollcan running: virtual" in stderr


def test_sighup_reloads_or_keeps_the_config(tmp_path) -> None:
    config = tmp_path / "gw.toml"
    config.write_text("rate_hz = 50.0\nhealth_interval = 0.2\n")
    proc, sock = _start(tmp_path, "--config", str(config))
    try:
        _wait_for(sock, "READY=1")
        config.write_text("rate_hz = 20.0\nhealth_interval = 0.2\n")
        proc.send_signal(signal.SIGHUP)
        time.sleep(1.0)
        config.write_text("rate_hz = 'fast'\n")
        proc.send_signal(signal.SIGHUP)
        time.sleep(1.0)
        assert proc.poll() is None  # a bad file does not end the daemon
        proc.send_signal(signal.SIGTERM)
        status = proc.wait(10)
    finally:
        proc.kill()
        sock.close()
    stderr = proc.stderr.read()
    assert status == 0, stderr
    assert "SIGHUP: config reloaded" in stderr
    assert "20 Hz" in stderr  # the new rate was started
    assert "SIGHUP: config not reloaded, keeping the running one" in stderr
    assert "rate_hz = 'fast'" in stderr
    assert "health: " in stderr  # the periodic one-line summary


def test_bad_config_exits_with_status_2(tmp_path) -> None:
    config = tmp_path / "gw.toml"
    config.write_text("[bus]\ninterface = 3\n")
    proc = subprocess.run(
        [sys.executable, "-m", "rollcan", "run", "--config", str(config)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    assert f"{config}: bus.interface = 3: must be a non-empty string" in proc.stderr


def _kernel_has_can() -> bool:
    try:
        socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
    except OSError as exc:
        if exc.errno == errno.EAFNOSUPPORT:
            return False
        raise
    return True


@pytest.mark.skipif(_kernel_has_can(), reason="this kernel has CAN (tests/vm runs SocketCAN)")
def test_socketcan_on_a_kernel_without_can_says_so_once_and_never_runs(tmp_path) -> None:
    """errno 97 from socket(AF_CAN): one error naming the fix, no "rollcan running", no
    repeat at every back-off; the daemon goes on (the bus may come later) and stops."""
    config = tmp_path / "gw.toml"
    config.write_text("[bus]\nreopen_min = 0.05\nreopen_max = 0.1\n")
    proc, sock = _start(
        tmp_path, "--config", str(config), "--interface", "socketcan", "--channel", "vcan0"
    )
    try:
        _wait_for(sock, "READY=1")
        time.sleep(1.0)  # several back-offs of 0.05-0.1 s
        proc.send_signal(signal.SIGTERM)
        status = proc.wait(10)
    finally:
        proc.kill()
        sock.close()
    stderr = proc.stderr.read()
    assert status == 0, stderr
    errors = [line for line in stderr.splitlines() if "ERROR" in line]
    assert len(errors) == 1, stderr
    assert "the kernel has no CAN support" in errors[0]
    assert "modprobe can-raw" in errors[0] and "vcan" in errors[0]
    # python-can's virtual bus joins the threads of one process only: not the advice.
    assert "--interface udp_multicast" in errors[0] and "virtual" not in errors[0]
    assert "rollcan running" not in stderr
    assert re.search(r"\b([5-9]|[1-9]\d+) bus errors\b", stderr), stderr  # counted, each


@pytest.mark.skipif(_kernel_has_can(), reason="this kernel has CAN (tests/vm runs SocketCAN)")
def test_monitor_on_a_kernel_without_can_says_so() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "rollcan", "monitor", "--interface", "socketcan", "--once"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    assert "the kernel has no CAN support" in proc.stderr
    assert "modprobe can-raw" in proc.stderr
    assert "--interface udp_multicast" in proc.stderr and "virtual" not in proc.stderr
