"""The live daemon keeps going: refused reloads change nothing, loop errors are counted.

Real daemon, real virtual bus, real config files. The one fault injected is an estimator
bank that raises (a stand-in for a bug no test has found yet).
"""

from __future__ import annotations

import logging
import re
import threading
import time

import pytest

from rollcan.estimation import EstimatorBank
from rollcan.gateway.config import load_config
from rollcan.gateway.daemon import Daemon
from rollcan.gateway.notify import SystemdNotifier
from rollcan.gateway.stats import read_stats
from tests.gateway.fake_clock import FakeClock
from tests.gateway.notify_socket import notify_socket
from tests.gateway.scenario import left_turn, synthesise
from tests.gateway.test_daemon import _config, play, running


def _write_config(path, channel: str, extra: str = "") -> None:
    path.write_text(
        f"health_interval = 0.2\n{extra}[bus]\ninterface = 'virtual'\nchannel = '{channel}'\n"
    )


BAD_RELOADS = [
    # (file contents, what the log must say)
    (b"[inputs.ay_m]\nmessage = ['STEERING']\nsignal = 'LatAccel'\n", "inputs.ay_m.message"),
    (b"health_interval = 0.2\n# caf\xe9\n", "line 2: not UTF-8"),
    (b"[vehicle.roll]\nd_r1 = 1.0\nc_r1 = 5.0\nc_r2 = 9.81\n", "roll.c_r2 = 9.81"),
    (b"[bus]\ninterface = 'nosuch'\n", "bus.interface = 'nosuch'"),
    (b"[inputs]\n", "inputs: maps no input"),
    (b"rate_hz = [", "not valid TOML"),
]


def test_a_refused_reload_changes_nothing(tmp_path, channel, caplog) -> None:
    path = tmp_path / "gw.toml"
    _write_config(path, channel)
    config = load_config(path)
    daemon = Daemon(config, config_path=path, notifier=SystemdNotifier({}))
    log = synthesise(config, left_turn, 4.0)
    caplog.set_level(logging.INFO, logger="rollcan")
    with running(daemon):
        gateway, bank = daemon.gateway, daemon.gateway.bank
        player = threading.Thread(target=play, args=(channel, log))
        player.start()
        for contents, expected in BAD_RELOADS:
            time.sleep(0.3)
            before = gateway.counts_snapshot()
            path.write_bytes(contents)
            daemon.request_reload()
            deadline = time.monotonic() + 5.0
            while expected not in caplog.text and time.monotonic() < deadline:
                time.sleep(0.01)
            assert expected in caplog.text
            assert str(path) in caplog.text
            time.sleep(0.1)
            # The same gateway, bank and bus go on; the counts only grow.
            assert daemon.gateway is gateway and daemon.gateway.bank is bank
            after = gateway.counts_snapshot()
            assert after.steps > before.steps and after.received >= before.received
        player.join()
        time.sleep(0.1)
        # Every frame of the drive went to the one gateway that ran all along.
        counts = gateway.counts_snapshot()
        assert counts.received == counts.decoded == len(log)
        assert counts.total_rejected() == 0
        assert bank.last.phi > 0.01  # the bank that ran all along saw the left turn
        # A good file is taken: a new gateway, counts from zero.
        _write_config(path, channel, "rate_hz = 50.0\n")
        daemon.request_reload()
        deadline = time.monotonic() + 5.0
        while daemon.gateway is gateway and time.monotonic() < deadline:
            time.sleep(0.01)
        assert daemon.gateway is not gateway and daemon.config.rate_hz == 50.0
    assert caplog.text.count("SIGHUP: config not reloaded") == len(BAD_RELOADS)
    assert "Traceback" not in caplog.text  # ConfigErrors, said in one line each


class FailingBank(EstimatorBank):
    """The real bank, except that chosen calls of step raise."""

    def __init__(self, vehicle, config, fails) -> None:
        super().__init__(vehicle, config)
        self.fails = fails
        self.calls = 0
        self.raised = 0

    def step(self, inputs, dt):
        self.calls += 1
        if self.fails(self.calls):
            self.raised += 1
            raise RuntimeError(f"injected failure at step {self.calls}")
        return super().step(inputs, dt)


def test_an_exception_in_the_loop_is_logged_counted_and_the_loop_goes_on(
    project_config, channel, caplog
) -> None:
    banks: list[FailingBank] = []

    def make(config):
        banks.append(FailingBank(config.vehicle, config.estimator, lambda n: n % 7 == 0))
        return banks[-1]

    config = _config(project_config, channel, health_interval=0.2)
    daemon = Daemon(config, bank_factory=make, notifier=SystemdNotifier({}))
    caplog.set_level(logging.INFO, logger="rollcan")
    with running(daemon):
        time.sleep(0.6)
    assert daemon.status == 0
    (bank,) = banks
    counts = daemon.gateway.counts
    assert bank.raised >= 5 and counts.loop_errors == bank.raised
    assert counts.steps == bank.calls  # each failed step is counted as a step that ran
    failures = [r for r in caplog.records if "loop iteration failed" in r.getMessage()]
    # With the traceback, the first one and then at most one a health interval.
    assert failures and all(r.exc_info is not None for r in failures)
    assert len(failures) <= 1 + 0.6 / 0.2 + 1
    assert "RuntimeError: injected failure" in caplog.text
    assert "loop_errors " in caplog.text  # in the health line


@pytest.mark.parametrize("always", [False, True])
def test_the_watchdog_is_fed_only_by_iterations_that_complete(
    project_config, channel, tmp_path, always
) -> None:
    """A loop that fails at every step starves the watchdog: systemd restarts it."""

    def make(config):
        return FailingBank(config.vehicle, config.estimator, lambda n: always)

    with notify_socket(tmp_path) as (path, messages):
        notifier = SystemdNotifier({"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "100000"})
        daemon = Daemon(_config(project_config, channel), bank_factory=make, notifier=notifier)
        with running(daemon):
            time.sleep(0.5)
    assert messages[0].startswith("READY=1") and messages[-1] == "STOPPING=1"
    if always:
        assert "WATCHDOG=1" not in messages
        assert daemon.gateway.counts.loop_errors == daemon.gateway.counts.steps > 20
    else:
        assert messages.count("WATCHDOG=1") >= 5


def test_after_a_reload_the_stop_line_counts_from_the_start(tmp_path, channel, caplog) -> None:
    """A SIGHUP at 1 s of a 3 s run (fake clock): the stop line, the stats file's uptime
    and its counts cover the 3 s, not the 2 s since the reload."""
    path = tmp_path / "gw.toml"
    stats_file = tmp_path / "stats.json"
    _write_config(path, channel, f"stats_file = '{stats_file}'\n")
    daemon: Daemon

    def during(now: float, until: float) -> None:
        assert daemon.link is not None and daemon.link.opened.wait(5.0)
        if clock.start + 1.0 <= until and daemon.config is config:
            daemon.request_reload()
        if until - clock.start > 3.0:
            daemon.stop()

    clock = FakeClock(during=during)
    config = load_config(path)
    daemon = Daemon(
        config,
        config_path=path,
        notifier=SystemdNotifier({}),
        clock=clock,
        sleep=clock.sleep,
        wall=clock,
    )
    caplog.set_level(logging.INFO, logger="rollcan")
    assert daemon.run() == 0
    assert daemon.config is not config  # reloaded
    assert "SIGHUP: config reloaded" in caplog.text
    (line,) = [r.getMessage() for r in caplog.records if r.getMessage().startswith("stopped")]
    uptime, steps = re.search(r"stopped after ([\d.]+) s: .* (\d+) steps", line).groups()
    assert float(uptime) == pytest.approx(3.0, abs=0.02), line
    assert int(steps) == pytest.approx(300, abs=2), line  # 100 Hz from the start
    stats = read_stats(stats_file)
    assert stats["state"] == "stopped" and stats["counts"]["steps"] == int(steps)
    assert stats["uptime"] == pytest.approx(3.0, abs=0.02)
    assert stats["counts"]["sent"] == 3 * int(steps)  # three output frames a step
