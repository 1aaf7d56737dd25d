"""The daemon's loop on a fake clock: deterministic steps, deadlines and overruns.

The loop's `clock` and `sleep` are injected (FakeClock); frames are sent on the virtual bus
while the loop sleeps, so each step drains exactly the frames of its period. Two runs
give the same steps bit for bit, and a late wake-up is counted as the overruns it spans.
"""

from __future__ import annotations

import dataclasses
import json
import math

import can
import pytest

from rollcan.gateway.daemon import Daemon
from rollcan.gateway.notify import SystemdNotifier
from tests.gateway.fake_clock import FakeClock
from tests.gateway.scenario import left_turn, synthesise
from tests.gateway.test_daemon import OUTPUT_IDS, JournalGateway, _config, recorder

DURATION = 2.0  # s of fake time
LATE_AT = 1.0  # s after the start: one wake-up 2.5 periods late


def _run(config, channel: str, late: bool, on_step=None):
    """Run the daemon for DURATION s of fake time; (daemon, clock, output frames seen)."""
    log = synthesise(config, left_turn, DURATION)
    period = config.period
    pending = list(log)
    player = can.Bus(interface="virtual", channel=channel)
    daemon: Daemon

    def during(now: float, until: float) -> None:
        # The link thread opens the bus; the frames must not be sent before it is open.
        assert daemon.link is not None and daemon.link.opened.wait(5.0)
        while pending and pending[0].timestamp < until - clock.start:
            player.send(pending.pop(0))
        if until - clock.start > DURATION:
            daemon.stop()

    def overshoot(now: float, seconds: float) -> float:
        at = now + seconds - clock.start
        return 2.5 * period if late and abs(at - LATE_AT) < period / 2 else 0.0

    clock = FakeClock(during=during, overshoot=overshoot)
    daemon = Daemon(
        config,
        notifier=SystemdNotifier({}),
        gateway_factory=JournalGateway,
        clock=clock,
        sleep=clock.sleep,
        wall=clock,  # the bus's real stamps are then on another clock: used at the deadline
        on_step=on_step,
    )
    try:
        with recorder(channel) as seen:
            status = daemon.run()
    finally:
        player.shutdown()
    assert status == 0
    return daemon, clock, [m for m in seen if m.arbitration_id in OUTPUT_IDS]


def _steps(daemon: Daemon) -> list[tuple]:
    """(step time from the start, dt, output payloads, states) of every step."""
    journal = daemon.gateway.journal
    t0 = journal[0][1] if journal[0][0] == "step" else None
    assert t0 is not None  # the first step comes before any frame
    return [
        (e[1] - t0, e[2], [bytes(f.data) for f in e[3].frames], e[3].states)
        for e in journal
        if e[0] == "step"
    ]


@pytest.fixture
def config(project_config, channel, tmp_path):
    return _config(project_config, channel, health_interval=0.5, stats_file=tmp_path / "stats.json")


def test_the_loop_on_a_fake_clock_steps_every_deadline(config, channel) -> None:
    daemon, clock, outputs = _run(config, channel, late=False)
    steps = _steps(daemon)
    period = config.period
    n = round(DURATION / period) + 1  # deadlines 0, 1, ..., DURATION / period
    assert len(steps) == n
    assert clock.sleeps == n  # one sleep per deadline after the first, and the last
    for k, (t, dt, _, _) in enumerate(steps):
        assert t == pytest.approx(k * period, abs=1e-9)
        assert dt == pytest.approx(period, abs=1e-9)
    counts = daemon.gateway.counts
    assert counts.overruns == 0 and counts.loop_errors == 0
    assert counts.total_rejected() == 0 and counts.decoded == counts.received > 0
    # Every step but those before the bus opened (the first, at most) went onto the bus.
    computed = [payload for *_, frames, _ in steps for payload in frames]
    assert [bytes(m.data) for m in outputs] == computed[len(computed) - len(outputs) :]
    assert len(computed) - len(outputs) <= 3  # one step's state, warning and road frames
    assert max(s.phi for *_, s in steps) > 0.02  # rad: it saw the left turn
    stats = json.loads(config.stats_file.read_text())
    assert stats["state"] == "stopped"
    assert stats["uptime"] == pytest.approx(DURATION + period, abs=1e-9)  # s of fake time


def test_two_runs_on_a_fake_clock_are_the_same(config, channel) -> None:
    first = _steps(_run(config, channel, late=False)[0])
    second = _steps(_run(config, channel, late=False)[0])
    assert first == second


def test_a_late_wake_up_is_counted_as_the_deadlines_it_missed(config, channel) -> None:
    daemon, _, _ = _run(config, channel, late=True)
    period = config.period
    counts = daemon.gateway.counts
    assert counts.overruns == 2  # 2.5 periods late: two deadlines skipped
    dts = [dt for _, dt, _, _ in _steps(daemon)]
    long = [k for k, dt in enumerate(dts) if not math.isclose(dt, period, abs_tol=1e-9)]
    assert len(long) == 1
    assert dts[long[0]] == pytest.approx(3 * period, abs=1e-9)  # the true elapsed dt
    assert len(dts) == round(DURATION / period) + 1 - 2


def test_the_step_observer_sees_every_step_and_one_that_fails_is_dropped(config, channel):
    seen: list[float] = []
    daemon, _clock, _frames = _run(
        config, channel, late=False, on_step=lambda r: seen.append(r.now)
    )
    steps = [e[1] for e in daemon.gateway.journal if e[0] == "step"]
    assert len(steps) > 100 and seen == steps  # each step, after its frames, in order

    calls = 0

    def failing(_result) -> None:
        nonlocal calls
        calls += 1
        if calls == 3:
            raise RuntimeError("a viewer went away")

    daemon, _clock, frames = _run(config, channel, late=False, on_step=failing)
    assert calls == 3 and daemon.on_step is None  # dropped, not called again
    assert len([e for e in daemon.gateway.journal if e[0] == "step"]) == len(steps)
    assert daemon.gateway.counts.loop_errors == 0 and len(frames) > 0


def test_the_stats_file_is_current_within_a_second_of_the_start(config, channel) -> None:
    """With health lines a minute apart (the default), the stats file still carries the
    counts of the last second: `rollcan status` does not show the start's zeros."""
    config = dataclasses.replace(config, health_interval=60.0)
    period = config.period
    times: list[float] = []
    seen: list[tuple[int, dict]] = []  # (steps done, the stats file then)

    def look(result) -> None:
        times.append(result.now)
        if not seen and result.now - times[0] >= 1.5 - period / 2:
            seen.append((len(times), json.loads(config.stats_file.read_text())))

    daemon, _, _ = _run(config, channel, late=False, on_step=look)
    steps, stats = seen[0]
    # Written at most a second (and a step) before, with the counts of then.
    assert steps - round(1.0 / period) - 1 <= stats["counts"]["steps"] <= steps
    assert stats["uptime"] >= 1.5 - 1.0 - period
    assert stats["counts"]["decoded"] > 0 and stats["last_step"] is not None
    assert stats["state"] == "running" and stats["stats_interval"] == 1.0
    assert stats["rates"]["steps"] == pytest.approx(1.0 / period, rel=0.02)
    # One write a second, not one a step: at start, at 1 s and 2 s, at stop.
    final = json.loads(config.stats_file.read_text())
    assert final["state"] == "stopped" and final["writes"] == 4
    assert final["counts"]["steps"] == daemon.gateway.counts.steps
