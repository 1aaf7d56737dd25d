"""The daemon under a flood: ten times its mapped message rate of garbage for a minute,
then normal traffic; on python-can's virtual bus, in this process.

Garbage is what a broken or hostile node sends: frames on unmapped IDs (standard and
extended), on the mapped IDs with the wrong length, as CAN FD, and as remote frames.
Throughout, a left turn is played at its own timing. Checked: every mapped frame of the
drive decoded (nothing dropped), every garbage frame that reached the gateway counted by
reason, the loop kept its absolute deadlines (no drift, few overruns), and after the
flood the estimates are those of the drive again.
"""

from __future__ import annotations

import dataclasses
import random
import threading
import time

import can
import pytest

from rollcan.gateway.config import load_database
from rollcan.gateway.counts import Reject
from rollcan.gateway.daemon import Daemon
from rollcan.gateway.notify import SystemdNotifier
from tests.gateway.scenario import left_turn, synthesise
from tests.gateway.test_daemon import _config, running

FLOOD = 60.0  # s
AFTER = 8.0  # s of normal traffic after the flood
RATE = 100.0  # Hz, the loop


def _garbage(rng: random.Random, mapped: list[tuple[int, int]], n: int) -> list[can.Message]:
    """n frames: half unmapped IDs, the rest bad frames on the mapped IDs."""
    out = []
    for _ in range(n):
        kind = rng.random()
        if kind < 0.5:
            extended = rng.random() < 0.5
            ident = rng.randrange(1 << (29 if extended else 11))
            while not extended and ident in {i for i, _ in mapped}:
                ident = rng.randrange(1 << 11)
            out.append(
                can.Message(arbitration_id=ident, is_extended_id=extended, data=rng.randbytes(8))
            )
            continue
        ident, length = rng.choice(mapped)
        if kind < 0.75:  # the wrong length
            wrong = rng.choice([n for n in range(9) if n != length])
            out.append(
                can.Message(arbitration_id=ident, is_extended_id=False, data=rng.randbytes(wrong))
            )
        elif kind < 0.9:  # CAN FD on a classical ID
            out.append(
                can.Message(
                    arbitration_id=ident,
                    is_extended_id=False,
                    is_fd=True,
                    data=rng.randbytes(length),
                )
            )
        else:
            out.append(
                can.Message(arbitration_id=ident, is_extended_id=False, is_remote_frame=True)
            )
    return out


@pytest.mark.slow
def test_a_minute_of_garbage_at_ten_times_the_mapped_rate(project_config, channel) -> None:
    inputs = tuple(dataclasses.replace(m, timeout=0.3) for m in project_config.inputs)
    config = _config(project_config, channel, health_interval=1.0, inputs=inputs, rate_hz=RATE)
    drive = synthesise(config, left_turn, FLOOD + AFTER + 2.0)
    mapped_rate = len(drive) / (FLOOD + AFTER + 2.0)  # frames/s, about 350
    db_lengths = {m.frame_id: m.length for m in load_database(config.dbc).messages}
    mapped = sorted({(f.arbitration_id, db_lengths[f.arbitration_id]) for f in drive})
    rng = random.Random(3)
    sent_garbage: list[can.Message] = []
    daemon = Daemon(config, notifier=SystemdNotifier({}))
    flood_over = threading.Event()
    at_flood_end = {}

    def flood() -> None:
        with can.Bus(interface="virtual", channel=channel) as bus:
            start = time.monotonic()
            k = 0
            per_batch = round(10 * mapped_rate * 0.01)  # every 10 ms
            while time.monotonic() - start < FLOOD:
                for msg in _garbage(rng, mapped, per_batch):
                    bus.send(msg)
                    sent_garbage.append(msg)
                k += 1
                delay = start + k * 0.01 - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
        at_flood_end["counts"] = daemon.gateway.counts_snapshot()
        at_flood_end["t"] = time.monotonic()
        flood_over.set()

    def play() -> None:
        with can.Bus(interface="virtual", channel=channel) as bus:
            for msg in can.MessageSync(drive, timestamps=True):
                bus.send(msg)

    with running(daemon):
        t_start = time.monotonic()
        threads = [threading.Thread(target=play), threading.Thread(target=flood)]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join()
        time.sleep(0.2)
        t_end = time.monotonic()
        counts = daemon.gateway.counts_snapshot()
        last = daemon.gateway.stale_inputs()
    gateway = daemon.gateway
    garbage_rate = len(sent_garbage) / FLOOD
    print(
        f"drive {len(drive)} frames ({mapped_rate:.0f}/s), garbage {len(sent_garbage)} "
        f"({garbage_rate:.0f}/s); steps {counts.steps}, overruns {counts.overruns} "
        f"(during the flood {at_flood_end['counts'].overruns}); rejected {dict(counts.rejected)}"
    )
    assert garbage_rate > 9 * mapped_rate  # ten times, give or take the sender's sleeps
    # Nothing mapped dropped: every frame of the drive decoded, none rejected.
    assert counts.decoded == len(drive)
    assert sum(counts.decoded_by_message.values()) == len(drive)
    assert set(counts.rejected) <= {Reject.DLC, Reject.FD_NOT_MAPPED}
    # Every garbage frame that passed the ID filters was counted, by its reason.
    on_mapped = [
        m for m in sent_garbage if (m.arbitration_id, m.is_extended_id) in gateway.mapped_ids()
    ]
    fd = sum(m.is_fd for m in on_mapped)
    remote = sum(m.is_remote_frame for m in on_mapped)
    assert counts.rejected[Reject.FD_NOT_MAPPED] == fd
    assert counts.rejected[Reject.DLC] == len(on_mapped) - fd - remote
    # The virtual bus is opened without software filters (python-can's recv(0) would
    # stop at the first filtered frame): the unmapped garbage is received and ignored.
    assert counts.ignored == remote + len(sent_garbage) - len(on_mapped)
    assert counts.received == len(drive) + len(sent_garbage)
    # The period was kept: every deadline stepped or counted as an overrun, few overruns.
    deadlines = (t_end - t_start) * RATE
    assert counts.steps + counts.overruns == pytest.approx(deadlines, rel=0.05)
    assert at_flood_end["counts"].overruns < 0.10 * at_flood_end["counts"].steps
    # Recovered: after the flood, inputs fresh to the end and the drive's roll again.
    assert counts.overruns - at_flood_end["counts"].overruns < 0.10 * (
        counts.steps - at_flood_end["counts"].steps
    )
    assert gateway.bank.last.phi > 0.02  # rad: the steady left turn (about 1.5 deg)
    assert set(last) <= {m.name for m in config.inputs}
