"""The live daemon on python-can's virtual bus, in this process (the bus is in-process only).

A player sends a log at its own timing (can.MessageSync), the daemon steps on
time.monotonic(), a listener records everything; the offline run_frames over the frames
the listener saw must give the same outputs within quantisation.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import os
import socket
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager

import can
import pytest

from rollcan.estimation.signals import Estimator
from rollcan.gateway.config import GatewayConfig, with_bus
from rollcan.gateway.daemon import Daemon, open_python_can_bus
from rollcan.gateway.notify import SystemdNotifier
from rollcan.gateway.step import Gateway, run_frames
from tests.gateway.flaky_bus import FlakyBus
from tests.gateway.notify_socket import notify_socket
from tests.gateway.scenario import decode_outputs, left_turn, synthesise

OUTPUT_IDS = {928, 929, 930}
"""ROLLCAN_STATE, ROLLCAN_WARNING and ROLLCAN_ROAD of the project DBC."""


@contextmanager
def running(daemon: Daemon) -> Iterator[threading.Thread]:
    thread = threading.Thread(target=lambda: setattr(daemon, "status", daemon.run()))
    thread.start()
    try:
        assert daemon.running.wait(5.0), "daemon did not start"
        assert daemon.link.opened.wait(5.0), "bus did not open"
        yield thread
    finally:
        daemon.stop()
        thread.join(5.0)
        assert not thread.is_alive()


@contextmanager
def recorder(channel: str) -> Iterator[list[can.Message]]:
    """Everything sent on `channel` while the block runs, as received there."""
    frames: list[can.Message] = []
    bus = can.Bus(interface="virtual", channel=channel)

    class _Listener(can.Listener):
        def on_message_received(self, msg: can.Message) -> None:
            frames.append(msg)

    notifier = can.Notifier(bus, [_Listener()], timeout=0.01)
    try:
        yield frames
    finally:
        notifier.stop()
        while (msg := bus.recv(0.0)) is not None:  # what arrived after the last poll
            frames.append(msg)
        bus.shutdown()


def play(channel: str, frames: list[can.Message]) -> None:
    """Send `frames` at their own timing (python-can's MessageSync)."""
    with can.Bus(interface="virtual", channel=channel) as bus:
        for msg in can.MessageSync(frames, timestamps=True):
            bus.send(msg)


def _config(project_config: GatewayConfig, channel: str, **changes) -> GatewayConfig:
    return dataclasses.replace(with_bus(project_config, channel=channel), **changes)


class JournalGateway(Gateway):
    """The real Gateway, journaling every on_frame and step call in the order they ran."""

    def __init__(self, config: GatewayConfig, bank=None) -> None:
        super().__init__(config, bank)
        self.journal: list[tuple] = []
        self._journal_lock = threading.Lock()

    def on_frame(self, msg: can.Message, now: float) -> None:
        with self._journal_lock:
            self.journal.append(("frame", msg, now))
            super().on_frame(msg, now)

    def step(self, now: float, dt: float | None = None):
        with self._journal_lock:
            result = super().step(now, dt)
            # the overruns counted so far: deadlines the loop skipped before this step
            self.journal.append(("step", now, dt, result, self.counts.overruns))
            return result


def _state_frames(config, frames):
    return [d for d in decode_outputs(config, frames) if d["_name"] == "ROLLCAN_STATE"]


def _live_equals_offline(project_config, channel, log, p90, roll_tolerance):
    """Play `log` to the daemon and check its outputs against the offline step.

    Returns (config, recorded input frames, output frames, offline state dicts).
    """
    # Timeouts of 0.3 s: a loaded test machine stalls threads for 50 ms and more, which
    # would make inputs stale at slightly different steps live and offline.
    inputs = tuple(dataclasses.replace(m, timeout=0.3) for m in project_config.inputs)
    config = _config(project_config, channel, health_interval=0.5, inputs=inputs)
    daemon = Daemon(config, gateway_factory=JournalGateway)
    wall = time.time() - time.monotonic()
    with recorder(channel) as seen, running(daemon):
        play(channel, log)
        time.sleep(0.05)
    assert daemon.status == 0
    gateway = daemon.gateway
    inputs = [m for m in seen if m.arbitration_id not in OUTPUT_IDS]
    outputs = [m for m in seen if m.arbitration_id in OUTPUT_IDS]
    counts = gateway.counts
    assert len(inputs) == len(log)
    assert counts.received == len(log) == counts.decoded  # the filters pass only the inputs
    assert counts.total_rejected() == 0 and counts.ignored == 0

    # 1. What went onto the bus is exactly what the steps computed, in order.
    steps = [e for e in gateway.journal if e[0] == "step"]
    computed = [bytes(f.data) for e in steps for f in e[3].frames]
    # (The loop steps before the link thread has opened the bus; those are counted.)
    skipped = counts.send_skipped
    assert skipped <= 4 and counts.send_errors == 0
    assert [bytes(m.data) for m in outputs] == computed[skipped:]
    # 2. The same calls on a fresh Gateway (the offline path) give the same frames, bit
    #    for bit: the drain, the lock and the loop add and lose nothing.
    offline = Gateway(config)
    replayed = []
    for entry in gateway.journal:
        if entry[0] == "frame":
            offline.on_frame(entry[1], entry[2])
        else:
            replayed += [bytes(f.data) for f in offline.step(entry[1], entry[2]).frames]
    assert replayed == computed
    # 3. The loop ran on absolute 10 ms deadlines: every deadline was stepped or counted
    #    as an overrun (a loaded machine overruns; it must not drift or catch up). The
    #    span counted is the first step's to the last: deadlines skipped before the first
    #    step (a stall while the daemon starts) are overruns outside it.
    times = [e[1] for e in steps]
    overruns_in_span = counts.overruns - steps[0][4]
    assert all(
        b - a == pytest.approx(0.01 * round((b - a) / 0.01), abs=1e-6)
        for a, b in itertools.pairwise(times)
    )
    assert counts.steps + overruns_in_span == round((times[-1] - times[0]) / 0.01) + 1
    assert counts.overruns < 0.2 * counts.steps
    # 4. The log as the daemon's host would record it (candump-style: each frame stamped
    #    when it arrived), stepped by run_frames on the log's own clock as `rollcan
    #    replay` does, tracks the live roll to within two steps of timing: the median
    #    step within 0.05 deg, 90 % within `p90` deg, all within `roll_tolerance` (a gross
    #    error: a sign, a unit, a second). Not closer: the steps fall at another phase
    #    of the log, the live loop skips deadlines when late (stalls of 150 ms were seen
    #    on this shared machine), and the estimators are sensitive to both (measured offline
    #    on the DLC log: moving the step grid by 5 ms changes its roll by up to 0.26 deg,
    #    skipping every 10th step by 0.06 deg, stepping at 50 Hz by 0.19 deg; on the
    #    left turn 0.01 deg). Check 2 is the exact one. `wall` maps monotonic to log time.
    #    Measured here (6 runs): median miss 0; 90th percentile up to 0.16 deg on the
    #    DLC, 0.01 on the left turn; maximum up to 0.48 deg on the DLC, 0.04 on the left
    #    turn, and 1.6 deg on the DLC right after a 150 ms stall (2.29 in CI). The drain
    #    holds back frames stamped after the step's deadline: else a late wake-up lets a
    #    step use frames a replay gives to the next step.
    #    The recorder's frames carry their send time (the virtual bus stamps each frame
    #    with time.time() as it is sent, which in one process is its arrival time); not
    #    the daemon's on_frame times, which are the deadlines of the steps that drained
    #    them (a replay of those would only repeat check 2 on the live grid).
    received = inputs
    t0 = received[0].timestamp
    off_state = [_state_frames(config, r.frames)[0] for r in run_frames(Gateway(config), received)]
    misses = []
    for entry in steps:
        k = math.floor((entry[1] + wall - t0) / 0.01 + 1e-6)
        if 2 <= k < len(off_state) - 2:
            live = _state_frames(config, entry[3].frames)[0]["RollAngle"]
            window = [off["RollAngle"] for off in off_state[k - 2 : k + 3]]
            misses.append(max(min(window) - live, live - max(window), 0.0))
    misses.sort()
    print(
        f"live vs replay: {len(misses)} steps, median miss {misses[len(misses) // 2]:.3f}, "
        f"90% {misses[int(0.9 * len(misses))]:.3f}, max {misses[-1]:.3f} deg"
    )
    assert len(misses) > 0.8 * len(off_state)
    # A few LSB: a 0.02 deg median was seen on an idle machine too (phase of the grid).
    assert misses[len(misses) // 2] <= 0.05 + 1e-9
    assert misses[int(0.9 * len(misses))] <= p90 + 1e-9
    assert misses[-1] <= roll_tolerance + 1e-9
    return config, inputs, outputs, off_state


def test_end_to_end_matches_offline_step(project_config, channel) -> None:
    log = synthesise(project_config, left_turn, 3.0)
    config, inputs, outputs, off_state = _live_equals_offline(
        # p90 0.05 deg was seen in CI-like runs on this shared machine; 3x that.
        project_config,
        channel,
        log,
        p90=0.15,
        roll_tolerance=0.5,
    )
    assert off_state[-1]["RollAngle"] > 1.4  # deg: a real left-turn roll, not an idle zero
    t_in0 = inputs[0].timestamp
    warnings = [d for d in decode_outputs(config, outputs) if d["_name"] == "ROLLCAN_WARNING"]
    steady = [d for d in warnings if 1.0 < d["_t"] - t_in0 < 2.9]
    assert steady and all(d["PrimaryRollSource"] == Estimator.E5 for d in steady)
    assert all(d["FaultRollRate"] == 0 and d["FaultBus"] == 0 for d in steady)


@pytest.mark.slow  # 7.5 s of log played in real time
def test_end_to_end_on_a_simulated_scenario_log(project_config, channel, tmp_path) -> None:
    """The simulator's double lane change, written to a log file, read back and played."""
    scenarios = pytest.importorskip("rollcan.sim.scenarios", reason="needs rollcan[sim]")
    files = scenarios.generate("dlc", tmp_path, seed=0, fmt="log")
    # The first 7.5 s hold the whole manoeuvre (|a_y| up to 8 m/s^2); the rest is a
    # straight run-out, skipped to keep the test short. Played at the log's own speed.
    log = [m for m in can.LogReader(files.log) if m.timestamp < 7.5]
    # p90: 0.34 deg seen once on an idle machine after a loop stall (limit 0.3 then failed).
    # Maximum: 2.29 deg seen in CI after a stall; the roll peaks at 5.3 deg either way, so
    # a sign error misses by up to 10 deg and a unit by far more.
    *_, off_state = _live_equals_offline(project_config, channel, log, p90=0.6, roll_tolerance=3.0)
    rolls = [d["RollAngle"] for d in off_state]
    assert max(rolls) > 2.0 and min(rolls) < -2.0  # deg: it rolled both ways


def test_bus_errors_do_not_end_the_daemon(project_config, channel) -> None:
    config = _config(project_config, channel)
    config = dataclasses.replace(config, bus=dataclasses.replace(config.bus, reopen_min=0.02))
    fail_send, fail_recv = threading.Event(), threading.Event()
    opened = []

    def open_bus(cfg, filters):
        opened.append(time.monotonic())
        if fail_recv.is_set() and len(opened) % 2 == 0:
            raise can.CanInitializationError("injected open failure")
        return FlakyBus(open_python_can_bus(cfg, filters), fail_send, fail_recv)

    daemon = Daemon(config, open_bus=open_bus)
    with recorder(channel) as seen, running(daemon) as thread:
        time.sleep(0.2)
        fail_send.set()
        time.sleep(0.5)  # > 50 failed sends: the link reopens the bus, still failing
        fail_send.clear()
        time.sleep(0.2)
        fail_recv.set()
        time.sleep(0.3)  # receive and every other open fail: back-off, no exit
        fail_recv.clear()
        assert daemon.link.opened.wait(2.0)  # after at most one back-off (0.32 s)
        time.sleep(0.7)  # up for longer than STABLE_AFTER: the back-off starts anew
        bus = daemon.link.bus
        bus.shutdown()  # somebody closes the bus under the daemon
        deadline = time.monotonic() + 1.0
        while daemon.link.bus in (None, bus) and time.monotonic() < deadline:
            time.sleep(0.005)
        assert daemon.link.bus not in (None, bus)  # reopened within reopen_min and a recv
        time.sleep(0.2)
        assert thread.is_alive()
        t_end = time.monotonic()
    assert daemon.status == 0
    counts = daemon.gateway.counts
    assert counts.send_errors >= 50
    assert counts.bus_errors >= 3
    assert counts.bus_reopens >= 3
    warnings = [d for d in decode_outputs(config, seen) if d["_name"] == "ROLLCAN_WARNING"]
    flags = [d["FaultBus"] for d in warnings]
    # Frames went out before, between and after the failures; the first ones after a
    # failure say so, and the flag clears once said.
    assert flags[0] == 0 and flags[-1] == 0 and 1 in flags
    times = [d["_t"] for d in warnings]
    assert max(b - a for a, b in itertools.pairwise(times)) < 1.0
    assert time.time() - times[-1] < 0.2 + (time.monotonic() - t_end)


def test_notify_ready_and_watchdog_on_a_real_socket(project_config, channel, tmp_path) -> None:
    with notify_socket(tmp_path) as (path, messages):
        notifier = SystemdNotifier({"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "100000"})
        assert notifier.watchdog_interval == pytest.approx(0.05)
        daemon = Daemon(_config(project_config, channel, health_interval=0.2), notifier=notifier)
        with running(daemon):
            time.sleep(0.5)
    assert messages[0].startswith("READY=1")
    assert messages[-1] == "STOPPING=1"
    assert 6 <= messages.count("WATCHDOG=1") <= 12  # every 50 ms for 0.5 s
    assert any(m.startswith("STATUS=bus up") for m in messages)


def test_notify_never_blocks_the_loop(tmp_path) -> None:
    path = str(tmp_path / "notify")
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(path)  # and never read: the queue fills after a few datagrams
    notifier = SystemdNotifier({"NOTIFY_SOCKET": path})
    start = time.monotonic()
    sent = [notifier.watchdog() for _ in range(100)]
    assert time.monotonic() - start < 1.0
    assert sent[0] and not sent[-1]
    sock.close()


def test_notify_abstract_socket() -> None:
    name = f"rollcan-test-{os.getpid()}"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind("\0" + name)
    sock.settimeout(1.0)
    notifier = SystemdNotifier({"NOTIFY_SOCKET": "@" + name, "WATCHDOG_USEC": "2000000"})
    assert notifier.watchdog_interval == pytest.approx(1.0)
    assert notifier.ready()
    assert sock.recv(100) == b"READY=1"
    sock.close()
    assert not SystemdNotifier({}).ready()  # not under systemd: a silent no-op
    other_pid = SystemdNotifier({"WATCHDOG_USEC": "1000", "WATCHDOG_PID": "1"})
    assert other_pid.watchdog_interval is None  # the watchdog is meant for another process


def test_exit_on_error_ends_with_status_1(project_config, channel) -> None:
    config = _config(project_config, channel)
    config = dataclasses.replace(config, bus=dataclasses.replace(config.bus, exit_on_error=True))

    def open_bus(cfg, filters):
        raise can.CanInitializationError("no such interface")

    daemon = Daemon(config, open_bus=open_bus)
    start = time.monotonic()
    assert daemon.run() == 1
    assert time.monotonic() - start < 2.0
    assert daemon.gateway.counts.bus_errors == 1
