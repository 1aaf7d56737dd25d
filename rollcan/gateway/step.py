"""The one step shared by `rollcan run` and `rollcan replay`: frames in, frames out.

    gw = Gateway(config)
    gw.on_frame(msg, now)          # any number of times, from any thread
    result = gw.step(now)          # snapshot -> EstimatorBank.step -> encode
    for result in run_frames(gw, LogReader("drive.blf")): ...   # offline, on log time

Time is always passed in (s, any monotonic clock: log timestamps or time.monotonic());
nothing in here reads a clock, so a replay is deterministic.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import can

from rollcan.estimation import EstimatorBank, EstimatorConfig
from rollcan.estimation.adaptation import RollChoice
from rollcan.estimation.signals import Input, Inputs, States, input_set
from rollcan.gateway.config import GatewayConfig, load_database
from rollcan.gateway.counts import Counts
from rollcan.gateway.input_decoder import InputDecoder
from rollcan.gateway.log_time import RESTART, SAME, LogClock, gap_limit
from rollcan.gateway.output_encoder import OutputEncoder
from rollcan.gateway.receive_rules import step_of
from rollcan.gateway.store import SignalStore, Store, StoreFactory
from rollcan.vehicle import VehicleParams


class Bank(Protocol):
    """What the gateway needs of rollcan.estimation.EstimatorBank."""

    def step(self, inputs: Inputs, dt: float) -> States: ...

    def reset(self) -> None: ...


@runtime_checkable
class AdaptiveBank(Bank, Protocol):
    """A Bank that learns the car while driving (EstimatorBank): what the daemon and
    replay keep in the state file and report of the roll model."""

    roll_choice: RollChoice

    def adaptation_state(self) -> dict[str, object]: ...

    def restore_adaptation(self, state: dict[str, object], new_drive: bool = True) -> None: ...


def adaptive(bank: Bank | None) -> AdaptiveBank | None:
    """`bank` if it learns the car (`AdaptiveBank`), else None (a test's stand-in)."""
    return bank if isinstance(bank, AdaptiveBank) else None


def make_bank(vehicle: VehicleParams, estimator: EstimatorConfig) -> Bank:
    """The EstimatorBank for `vehicle` with the [estimator] settings."""
    return EstimatorBank(vehicle, estimator)


@dataclass(slots=True)
class StepResult:
    """One step: when, what went in, what came out, and the frames to send."""

    now: float
    """Step time, s (the caller's clock)."""
    dt: float
    """Time since the previous step, s, as given to the estimator."""
    inputs: Inputs
    states: States
    faults: Input
    """Mapped inputs that were stale, invalid or had a frame rejected since the last step."""
    frames: list[can.Message] = field(default_factory=list)
    bus_fault: bool = False
    """FaultBus as sent in `frames`."""
    bus_fault_seq: int = 0


class Gateway:
    """Codec + signal store + estimator bank + encoder for one configuration.

    `bank`: the estimator bank (default: an EstimatorBank for the config); `store`: what
    builds the signal store (default SignalStore; the columnar replay gives its
    ColumnStore). `on_frame`, `step` and the count and fault methods may be called from
    different threads (the daemon receives and steps in one; a caller may read counts from
    another): they hold one lock. The estimator runs outside it.
    """

    def __init__(
        self,
        config: GatewayConfig,
        bank: Bank | None = None,
        store: StoreFactory = SignalStore,
    ) -> None:
        self.config = config
        self.counts = Counts()
        self._lock = threading.Lock()
        db = load_database(config.dbc)
        self.decoder = InputDecoder(db, config.inputs, self.counts)
        self.store: Store = store(config.inputs, self.counts, self.decoder.states)
        self.encoder = OutputEncoder(load_database(config.output.dbc), config.output, self.counts)
        self.bank = bank if bank is not None else make_bank(config.vehicle, config.estimator)
        self._mapped = Input(0)
        for m in config.inputs:
            self._mapped |= m.flag
        self._flag_of = {m.name: m.flag for m in config.inputs}
        self._bit_of = {name: int(flag) for name, flag in self._flag_of.items()}
        self._mapped_bits = int(self._mapped)
        self._last_step: float | None = None
        self._bus_fault_seq = 0  # incremented by every mark; 0 = no fault pending
        self._bus_fault_cleared = 0

    def can_filters(self) -> list[dict[str, int | bool]]:
        """python-can receive filters for the mapped IDs."""
        return self.decoder.can_filters()

    @property
    def mapped_inputs(self) -> Input:
        """The inputs the config maps (a bit each)."""
        return self._mapped

    def mapped_ids(self) -> frozenset[tuple[int, bool]]:
        """(arbitration ID, extended) of the messages this gateway decodes."""
        return self.decoder.message_ids()

    def count_skipped(self, n: int) -> None:
        """Count `n` frames a log reader skipped as unmapped (as on_frame counts them)."""
        with self._lock:
            self.decoder.count_skipped(n)

    def on_frame(self, msg: can.Message, now: float) -> None:
        """Decode and store one received frame; `now` is its arrival time, s."""
        with self._lock:
            if msg.is_error_frame:
                # An error frame (SocketCAN reports bus-off, error-passive, lost
                # arbitration this way) means the bus is in trouble: tell the receivers.
                self._bus_fault_seq += 1
            for name, value, sensor_valid in self.decoder.decode(msg, now):
                self.store.update(name, value, sensor_valid, now)

    def mark_bus_fault(self) -> None:
        """The bus failed: set FaultBus in every frame until `clear_bus_fault`."""
        with self._lock:
            self._bus_fault_seq += 1

    def clear_bus_fault(self, result: StepResult) -> None:
        """`result`'s frames, FaultBus set, have gone out: the receivers have been told.

        A fault marked after `result` was encoded stays set for the next frames.
        """
        with self._lock:
            self._bus_fault_cleared = max(self._bus_fault_cleared, result.bus_fault_seq)

    def counts_snapshot(self) -> Counts:
        """A consistent copy of the counts (safe while another thread keeps counting)."""
        with self._lock:
            return self.counts.copy()

    def stale_inputs(self) -> list[str]:
        """Inputs stale at the last step."""
        with self._lock:
            return self.store.stale_names()

    def step(self, now: float, dt: float | None = None) -> StepResult:
        """One estimator step at time `now`, s.

        dt defaults to the time since the previous step (the loop period on the first),
        so a skipped deadline gives the estimator the true elapsed time.
        """
        if not math.isfinite(now):
            raise ValueError(f"step time must be a finite number of seconds, got {now!r}")
        if dt is None:
            dt = self.config.period if self._last_step is None else now - self._last_step
        self._last_step = now
        with self._lock:
            inputs, stale = self.store.snapshot(now)
            # Plain ints: IntFlag operators are slow on the per-step path.
            rejected = 0
            for name in self.decoder.take_rejected():
                rejected |= self._bit_of[name]
            seq = self._bus_fault_seq
            bus_fault = seq > self._bus_fault_cleared
            self.counts.steps += 1
        mapped = self._mapped_bits
        faults = (int(stale) | rejected | (mapped & ~inputs.usable_bits())) & mapped
        states = self.bank.step(inputs, dt)
        faults = input_set(faults | (int(states.frozen) & mapped))  # stuck sensors, as the bank saw
        with self._lock:
            if states.restarted:
                self.counts.estimator_restarts += 1
            frames = self.encoder.encode(states, faults, bus_fault, now)
        return StepResult(now, dt, inputs, states, faults, frames, bus_fault, seq)

    def reset(self) -> None:
        """Forget all inputs and estimator state (e.g. before a new log)."""
        with self._lock:
            self.store.clear()
            self._last_step = None
        self.bank.reset()


def run_frames(
    gateway: Gateway,
    frames: Iterable[can.Message],
    rate_hz: float | None = None,
    clock: LogClock | None = None,
) -> Iterator[StepResult]:
    """Step `gateway` over recorded frames on the log's own clock.

    Step k runs at t0 + k / rate_hz (t0 = the first frame's time, rate_hz defaults to the
    config's), after every frame that arrived at or before it has been fed with its
    arrival time (`receive_rules.step_of`). Arrival times follow the replay time rule of
    rollcan.gateway.log_time (`clock`, made here if not given; its report says what it
    did): for a log whose clock runs forward they are the frames' own timestamps. A
    restart (a gap in the log) resets the gateway and starts the steps anew at the frame
    after the gap. Stops at the first step at or after the last frame.
    """
    period = 1.0 / (rate_hz or gateway.config.rate_hz)
    if clock is None:
        clock = LogClock(period, gap_limit(m.timeout for m in gateway.config.inputs))
    t0 = 0.0
    k = 0
    started = False
    for msg, t, kind in clock.arrivals(frames):
        if kind != SAME:
            if kind == RESTART:
                gateway.reset()
            t0, k, started = t, 0, True
        # Deadlines are t0 + k * period, never a running sum, so long logs do not drift.
        due = step_of(t, t0, period, k)
        while k < due:
            yield gateway.step(t0 + k * period, period)
            k += 1
        gateway.on_frame(msg, t)
    if started:
        yield gateway.step(t0 + k * period, period)
