"""BusLink on python-can's virtual bus: the drain before each step, its bound, its failures."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import can
import pytest

from rollcan.gateway.buslink import AGE_WINDOW, DRAIN_MAX, BusLink
from rollcan.gateway.daemon import open_bus_config
from rollcan.gateway.schema import BusConfig
from rollcan.gateway.step import Gateway
from tests.gateway.flaky_bus import FlakyBus
from tests.gateway.scenario import left_turn, synthesise

UNMAPPED_IDS = (0x123, 0x7FE)


def _link(gateway: Gateway, open_bus, **kwargs) -> BusLink:
    link = BusLink(
        open_bus=open_bus,
        on_frame=gateway.on_frame,
        on_fault=gateway.mark_bus_fault,
        counts=gateway.counts,
        **kwargs,
    )
    link.start()
    assert link.opened.wait(5.0)
    return link


def _wait_until(condition, timeout: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.002)
    return True


def test_a_bounded_drain_loses_nothing(project_config, channel) -> None:
    """More than DRAIN_MAX frames pending: each drain takes at most that; all get decoded.

    Unmapped frames between them must not end a drain early, as recv(timeout=0) on a
    software-filtered bus would: the daemon opens the virtual bus without filters and
    the decoder counts the unmapped frames as ignored.
    """
    gateway = Gateway(project_config)
    filters = gateway.can_filters()
    bus_config = BusConfig(interface="virtual", channel=channel)
    link = _link(gateway, lambda: open_bus_config(bus_config, filters))
    log = synthesise(project_config, left_turn, 3.0)
    mapped = len(log)
    assert mapped > 2 * DRAIN_MAX
    try:
        with can.Bus(interface="virtual", channel=channel) as player:
            for i, msg in enumerate(log):
                player.send(msg)
                if i % 3 == 0:  # a third as many unrelated frames, in runs of two
                    for frame_id in UNMAPPED_IDS:
                        player.send(can.Message(arbitration_id=frame_id, data=bytes(8)))
        sent = mapped + 2 * len(range(0, mapped, 3))
        handed = []
        for _ in range(10):
            now = time.monotonic()
            handed.append(link.drain(now))
            gateway.step(now, 0.01)
    finally:
        link.stop()
    assert all(n <= DRAIN_MAX for n in handed)
    assert sum(handed) == sent
    assert handed[-1] == 0  # drained to the end
    assert link.drains_capped == sent // DRAIN_MAX  # those that stopped at the bound
    counts = gateway.counts
    assert counts.received == sent
    assert counts.decoded == mapped
    assert counts.ignored == sent - mapped
    assert counts.total_rejected() == 0
    assert counts.bus_errors == 0


def test_drain_hands_over_what_came_before_the_deadline(project_config, channel) -> None:
    """Frames stamped after the step's deadline wait for the next step; each arrives at
    its stamp on the loop's clock (its samples' age counts), unless that is on another
    clock or older than AGE_WINDOW: then at the deadline of the step that takes it."""
    gateway = Gateway(project_config)
    seen: list[tuple[int, float]] = []
    link = BusLink(
        open_bus=lambda: can.Bus(interface="virtual", channel=channel),
        on_frame=lambda msg, now: seen.append((msg.arbitration_id, now)),
        on_fault=gateway.mark_bus_fault,
        counts=gateway.counts,
    )
    link.start()
    try:
        assert link.opened.wait(5.0)
        assert link.drain(time.monotonic()) == 0  # nothing pending: no wait, nothing handed
        with can.Bus(interface="virtual", channel=channel) as player:
            for _ in range(3):
                player.send(can.Message(arbitration_id=0x0C2, data=bytes(8)))
            time.sleep(0.001)
            deadline = time.monotonic()
            time.sleep(0.001)
            player.send(can.Message(arbitration_id=0x130, data=bytes(8)))  # after it
        assert link.drain(deadline) == 3
        assert [frame_id for frame_id, _ in seen] == [0x0C2] * 3
        # sent 1 ms and more before the deadline: arrived then, not at the deadline
        assert all(deadline - AGE_WINDOW < t < deadline - 0.0005 for _, t in seen)
        nxt = deadline + 0.01
        assert link.drain(nxt) == 1
        assert seen[3][0] == 0x130 and deadline < seen[3][1] < nxt
        # A stamp behind the wall clock or far ahead of it is on another clock (an
        # adapter's): used when drained. One slightly ahead waits for its deadline, and
        # the frames after it with it (the order is kept).
        stamps = [(12.5, 0x131), (2e9, 0x132), (time.time() + 0.55, 0x133), (12.6, 0x134)]
        with can.Bus(interface="virtual", channel=channel, preserve_timestamps=True) as other:
            for stamp, frame_id in stamps:
                other.send(can.Message(timestamp=stamp, arbitration_id=frame_id, data=bytes(8)))
        now = time.monotonic()
        assert link.drain(now) == 2
        assert link.drain(now + 0.01) == 0
        assert link.drain(now + 0.6) == 2
        assert seen[4:6] == [(0x131, now), (0x132, now)]
        assert seen[6][0] == 0x133 and seen[6][1] == pytest.approx(now + 0.55, abs=0.02)
        assert seen[7] == (0x134, now + 0.6)
    finally:
        link.stop()
    assert gateway.counts.bus_errors == 0


def test_a_receive_error_in_drain_marks_fault_bus_and_reopens(project_config, channel) -> None:
    gateway = Gateway(project_config)
    fail = threading.Event()
    opened: list[FlakyBus] = []

    def open_bus() -> FlakyBus:
        bus = FlakyBus(can.Bus(interface="virtual", channel=channel), fail_recv=fail)
        opened.append(bus)
        return bus

    link = _link(gateway, open_bus, reopen_min=0.05)
    try:
        assert gateway.step(0.0, 0.01).bus_fault is False
        fail.set()
        assert link.drain(time.monotonic()) == 0
        assert link.bus is None and not link.up  # closed at once, by the loop thread
        assert gateway.counts.bus_errors == 1
        down = gateway.step(0.01, 0.01)
        assert down.bus_fault is True
        assert link.send(down.frames[0]) is False  # the step's sends are skipped, not errors
        assert gateway.counts.send_skipped == 1 and gateway.counts.send_errors == 0
        fail.clear()
        assert _wait_until(lambda: link.up)  # the link thread reopens after reopen_min
        assert len(opened) == 2 and link.bus is opened[1]
        assert gateway.counts.bus_reopens == 1 and gateway.counts.bus_errors == 1
        # FaultBus stays set until frames carrying it have gone out.
        result = gateway.step(0.02, 0.01)
        assert result.bus_fault is True
        assert all(link.send(frame) for frame in result.frames)
        gateway.clear_bus_fault(result)
        assert gateway.step(0.03, 0.01).bus_fault is False
    finally:
        link.stop()
    assert link.stopped and not link.up


def test_a_receive_error_with_exit_on_error_ends_the_link(project_config, channel) -> None:
    gateway = Gateway(project_config)
    fail = threading.Event()
    link = _link(
        gateway,
        lambda: FlakyBus(can.Bus(interface="virtual", channel=channel), fail_recv=fail),
        exit_on_error=True,
    )
    try:
        fail.set()
        link.drain(time.monotonic())
        assert isinstance(link.fatal, can.CanOperationError)
        assert link.stopped and not link.up
        assert gateway.counts.bus_errors == 1
        assert gateway.step(0.0, 0.01).bus_fault is True
    finally:
        link.stop()


def _thread_cpu(native_id: int) -> float:
    with open(f"/proc/self/task/{native_id}/schedstat") as f:
        return int(f.read().split()[0]) / 1e9


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="needs Linux /proc")
def test_the_link_thread_sleeps_while_the_bus_is_up(project_config, channel) -> None:
    """Frames arriving do not wake the link thread: only the drain touches them."""
    gateway = Gateway(project_config)
    link = _link(gateway, lambda: can.Bus(interface="virtual", channel=channel))
    try:
        thread = next(t for t in threading.enumerate() if t.name == "rollcan-link")
        time.sleep(0.05)  # past its open
        before = _thread_cpu(thread.native_id)
        with can.Bus(interface="virtual", channel=channel) as player:
            for _ in range(DRAIN_MAX):
                player.send(can.Message(arbitration_id=0x123, data=bytes(8)))
        time.sleep(0.1)
        assert link.drain(time.monotonic()) == DRAIN_MAX
        assert _thread_cpu(thread.native_id) - before < 0.002  # s: it did not run
    finally:
        link.stop()
    assert not thread.is_alive()
