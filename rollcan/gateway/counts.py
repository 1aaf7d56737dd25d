"""What the gateway counts: every frame in, every frame out, every rejection by reason.

Nothing is dropped silently: a received frame is exactly one of decoded, ignored
(unmapped ID, or a multiplexer value no input reads), error frame or rejected (one
reason); a decoded frame can still reject
single signals (out of range, not finite, the sensor's own valid bit clear).
"""

from __future__ import annotations

import copy
import dataclasses
from collections import Counter
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any


class Reject(StrEnum):
    """Why a frame or a signal was not used."""

    DLC = "dlc"  # payload length differs from the DBC's
    CRC = "crc"
    COUNTER = "counter"  # alive counter jumped beyond max_delta_counter + frames rejected between
    COUNTER_REPEATED = "counter_repeated"  # alive counter the same as the frame before
    DECODE = "decode"  # cantools could not decode the payload
    FD_NOT_MAPPED = "fd_not_mapped"  # a CAN FD frame on the ID of a classical message
    TIME = "time"  # its arrival time is not a finite number
    RANGE = "range"  # signal outside the DBC's [min, max]
    NOT_FINITE = "not_finite"
    IMPLAUSIBLE = "implausible"  # inside the DBC range, beyond any real vehicle's (SI limit)
    SENSOR_INVALID = "sensor_invalid"  # the sensor's own valid bit is clear


FRAME_REASONS = (
    Reject.DLC,
    Reject.CRC,
    Reject.COUNTER,
    Reject.COUNTER_REPEATED,
    Reject.DECODE,
    Reject.FD_NOT_MAPPED,
    Reject.TIME,
)
"""Reasons that reject a whole frame; the others reject one signal of a decoded frame."""


@dataclass(slots=True)
class Counts:
    """Running totals since start. Keys of the Counters are names (message, input, signal)."""

    received: int = 0
    decoded: int = 0
    ignored: int = 0
    error_frames: int = 0
    rejected: Counter[Reject] = field(default_factory=Counter)
    """Frames rejected, by reason."""
    signal_rejected: Counter[tuple[str, Reject]] = field(default_factory=Counter)
    """Signals of decoded frames rejected, by (input name, reason)."""
    decoded_by_message: Counter[str] = field(default_factory=Counter)
    ignored_mux: Counter[str] = field(default_factory=Counter)
    """Frames of a mapped multiplexed message whose multiplexer value no input reads, by
    message (they count in `ignored` too, after passing the message's checks)."""
    counter_jumps: Counter[str] = field(default_factory=Counter)
    """Frames accepted after their alive counter jumped by 2..max_delta_counter (frames
    lost in between), by message; a step over frames rejected for their length, decode
    or checksum is none (those were received, and widen the window as much)."""
    went_stale: Counter[str] = field(default_factory=Counter)
    """How often each input turned stale (fresh -> stale transitions)."""
    steps: int = 0
    overruns: int = 0
    """Loop deadlines missed (each skipped deadline counts once)."""
    sent: int = 0
    send_errors: int = 0
    send_skipped: int = 0
    """Output frames not sent because the bus was down."""
    clipped: Counter[str] = field(default_factory=Counter)
    """Output values clipped to the DBC range, by signal."""
    not_finite_out: Counter[str] = field(default_factory=Counter)
    """Output values that were NaN/inf and sent as 0 with their valid bit clear, by signal."""
    output_bus_received: int = 0
    """Frames received on the [output_bus] (drained each step so no queue grows; unused)."""
    bus_errors: int = 0
    bus_reopens: int = 0
    estimator_restarts: int = 0
    """Steps whose dt exceeded the estimators' max_dt (a stall): every estimator restarted."""
    loop_errors: int = 0
    """Loop iterations that raised (logged with the traceback; the loop went on)."""

    def total_rejected(self) -> int:
        """Frames rejected for any reason."""
        return sum(self.rejected.values())

    def copy(self) -> Counts:
        """An independent copy (for rates between two health lines, and the stats file each
        second): each Counter copied, its keys and counts being immutable (a quarter of
        copy.deepcopy's time)."""
        out = copy.copy(self)
        for f in dataclasses.fields(out):
            value = getattr(out, f.name)
            if isinstance(value, Counter):
                setattr(out, f.name, Counter(value))
        return out

    def add(self, other: Counts) -> None:
        """Add `other`'s totals to these (a reloaded daemon's counts go on from the
        config before)."""
        for f in dataclasses.fields(self):
            mine = getattr(self, f.name)
            if isinstance(mine, Counter):
                mine.update(getattr(other, f.name))
            else:
                setattr(self, f.name, mine + getattr(other, f.name))


def _fmt(counter: Counter[Any]) -> str:
    names = {(":".join(k) if isinstance(k, tuple) else str(k)): v for k, v in counter.items()}
    items = sorted(names.items())
    return ",".join(f"{k}={v}" for k, v in items if v) or "0"


def summary(now: Counts, before: Counts, interval: float, stale: list[str]) -> str:
    """One health line: rates over the last `interval` s, totals, and the stale inputs."""
    interval = max(interval, 1e-9)
    rx = (now.received - before.received) / interval
    tx = (now.sent - before.sent) / interval
    steps = (now.steps - before.steps) / interval
    per_message = ",".join(
        f"{name}={(n - before.decoded_by_message[name]) / interval:.0f}/s"
        for name, n in sorted(now.decoded_by_message.items())
    )
    return (
        f"health: rx {rx:.1f}/s tx {tx:.1f}/s steps {steps:.1f}/s "
        f"decoded {per_message or 'none'} | "
        f"decoded {now.decoded} ignored {now.ignored} error_frames {now.error_frames} "
        f"rejected {_fmt(now.rejected)} signals_rejected {_fmt(now.signal_rejected)} "
        f"counter_jumps {_fmt(now.counter_jumps)} ignored_mux {_fmt(now.ignored_mux)} | "
        f"overruns {now.overruns} send_errors {now.send_errors} send_skipped {now.send_skipped} "
        f"bus_errors {now.bus_errors} reopens {now.bus_reopens} clipped {_fmt(now.clipped)} "
        f"restarts {now.estimator_restarts} loop_errors {now.loop_errors} | "
        f"stale {','.join(stale) or 'none'}"
    )
