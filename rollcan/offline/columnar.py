"""The columnar replay: a log's frames as numpy blocks through the gateway's own step.

`run_blocks(gateway, blocks, clock)` gives the StepResults `gateway.run_frames` gives for
the same frames, step for step (tests/offline/test_columnar.py compares every scenario's
outputs byte for byte). What it does differently is only how the frames get into the step:

- the replay time rule (`LogClock`) takes runs of ordinary stamps at once
  (`LogClock.ordinary`) and anything else frame by frame (`push`);
- each frame is given the step it is fed before (`receive_rules.step_of_block`, the block
  form of run_frames' `step_of`);
- the frames of each message `receive_rules.block_problem` accepts are checked and
  decoded as arrays (`receive_rules.receive_block`, the block form of the rules the
  decoder runs per frame), and the store's snapshot of each step (the last good value of
  each input, its staleness, its valid bit: `receive_rules.collect_block`) is found by
  searching the steps' indices (`ColumnStore`, the gateway's store: `Gateway(config,
  store=ColumnStore)`); a classical payload over 8 bytes on their IDs is one of them
  too (its length rejects it, in order with the message's other frames);
- everything else (error, remote and CAN FD frames; messages that are multiplexed, J1939,
  with another checksum; unmapped frames a reader built) goes through `Gateway.on_frame`
  right before the step it belongs to, as in run_frames; unmapped plain frames are only
  counted (received, ignored);
- `Gateway.step` runs per step as always: the bank, the faults, the encoder.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
from collections.abc import Iterable, Iterator

import can
import numpy as np

from rollcan.estimation.signals import AGE_FIELD, Input, Inputs
from rollcan.gateway.counts import Counts
from rollcan.gateway.log_time import RESTART, SAME, LogClock
from rollcan.gateway.message_state import MessageState
from rollcan.gateway.receive_rules import (
    InputSlot,
    block_problem,
    collect_block,
    receive_block,
    step_of_block,
)
from rollcan.gateway.schema import INPUT_FLAGS, InputMapping
from rollcan.gateway.step import Gateway, StepResult
from rollcan.gateway.store import SignalStore
from rollcan.offline.frame_blocks import FrameBlock

_FIELDS = tuple(f.name for f in dataclasses.fields(Inputs) if f.name != "valid")
_DEFAULTS = tuple(getattr(Inputs(), name) for name in _FIELDS)
_PUSHED_AFTER_ANOMALY = 64
"""Frames taken one at a time after one the rule must look at, before trying runs again."""


def columnar_states(states: Iterable[MessageState]) -> dict[str, str | None]:
    """Message name -> why its frames stay per frame (None: they go in blocks). A J1939
    message is matched by PGN, its IDs vary: per frame."""
    return {s.name: "J1939 (matched by PGN)" if s.j1939 else block_problem(s) for s in states}


class ColumnStore:
    """The gateway's store on the columnar path (`Gateway(config, store=ColumnStore)`):
    each step's snapshot of the inputs of the messages taken in blocks comes precomputed
    (`load`) from their slots; the other inputs live in a SignalStore that
    `Gateway.on_frame` updates as usual."""

    def __init__(
        self, mappings: tuple[InputMapping, ...], counts: Counts, states: list[MessageState]
    ) -> None:
        in_blocks = {name for name, why in columnar_states(states).items() if why is None}
        owned = {
            name: slot for st in states if st.name in in_blocks for name, slot in st.slots.items()
        }
        self.slots: dict[str, InputSlot] = {
            m.name: owned[m.name] for m in mappings if m.name in owned
        }
        """The inputs taken in blocks: their latest value, between the steps computed."""
        columnar = set(self.slots)
        self.fallback = SignalStore(
            tuple(m for m in mappings if m.name not in columnar), counts, states
        )
        self._fallback_names = [m.name for m in mappings if m.name not in columnar]
        # an input's sample age comes with it, from whichever store holds the input
        self._from_rows = [
            (k, name)
            for k, name in enumerate(_FIELDS)
            if name not in self._fallback_names
            and name not in {AGE_FIELD.get(f) for f in self._fallback_names}
        ]
        self._rows: list = []
        self._valid: list[int] = []
        self._stale: list[int] = []
        self._next = 0
        self._flags: dict[int, Input] = {}
        self._last_stale = 0

    def load(self, rows: list, valid: list[int], stale: list[int]) -> None:
        """The next steps' values (one list per step, `_FIELDS` order) and bits."""
        self._rows, self._valid, self._stale, self._next = rows, valid, stale, 0

    def _flag(self, bits: int) -> Input:
        flag = self._flags.get(bits)
        if flag is None:
            flag = self._flags[bits] = Input(bits)
        return flag

    def update(self, name: str, value: float, sensor_valid: bool, now: float) -> None:
        self.fallback.update(name, value, sensor_valid, now)

    def snapshot(self, now: float) -> tuple[Inputs, Input]:
        i = self._next
        self._next = i + 1
        valid, stale = self._valid[i], self._stale[i]
        if self._fallback_names:
            inputs, fb_stale = self.fallback.snapshot(now)
            row = self._rows[i]
            for k, name in self._from_rows:
                setattr(inputs, name, row[k])
            valid |= int(inputs.valid)
            stale |= int(fb_stale)
            inputs.valid = self._flag(valid)
        else:
            inputs = Inputs(*self._rows[i])
            inputs.valid = self._flag(valid)
        self._last_stale = stale
        return inputs, self._flag(stale)

    def stale_names(self) -> list[str]:
        return [name for name in _FIELDS if self._last_stale & int(INPUT_FLAGS[name])]

    def clear(self) -> None:
        self.fallback.clear()
        for slot in self.slots.values():
            slot.clear()


class ColumnarRun:
    """Steps `gateway` over FrameBlocks on the log's clock (see the module docstring).

    The gateway must have been built with `store=ColumnStore` to run; any gateway tells
    which messages would stay per frame (`fallback`)."""

    def __init__(self, gateway: Gateway, clock: LogClock) -> None:
        self.gateway = gateway
        self.clock = clock
        self.period = 1.0 / gateway.config.rate_hz
        decoder = gateway.decoder
        self.columns: dict[int, MessageState] = {}
        """Frame key (ID, bit 32 for extended) -> the state of a message taken in blocks."""
        self.fallback: dict[str, str] = {}
        """Message name -> why it stays on the per-frame path."""
        self.per_frame_keys: set[int] = set()
        why_of = columnar_states(decoder.states)
        for state in decoder.states:
            why = why_of[state.name]
            key = state.message.frame_id + (1 << 32 if state.message.is_extended_frame else 0)
            if why is None:
                self.columns[key] = state
            else:
                self.fallback[state.name] = why
                if not state.j1939:
                    self.per_frame_keys.add(key)
        self.j1939 = decoder.has_j1939()
        store = gateway.store
        self.store = store if isinstance(store, ColumnStore) else None
        """The gateway's ColumnStore (None: this gateway cannot run in blocks)."""
        self.bits = {m.name: int(INPUT_FLAGS[m.name]) for m in gateway.config.inputs}
        self.pending = 0  # rejected bits of frames fed after the last step
        self.t0 = 0.0
        self.k = 0
        self.started = False
        self._names_of: dict[int, list[str]] = {}
        self._pool: FrameBlock | None = None
        self._pool_first = 0  # the pool's first frame's number (frames counted from 0)
        self._taken = 0  # frames given to the clock

    # --- the clock ----------------------------------------------------------------------

    def _release(self, block: FrameBlock | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(frame numbers, arrivals s, kinds) the clock releases with `block` (None: the
        log's end), in release order."""
        clock = self.clock
        refs: list[np.ndarray] = []
        times: list[np.ndarray] = []
        kinds: list[np.ndarray] = []

        def add(items) -> None:
            for ref, t, kind in items:
                refs.append(np.array([ref]))
                times.append(np.array([t]))
                kinds.append(np.array([kind]))

        if block is None:
            add(clock.end())
        else:
            stamps, first, i, n = block.stamp, self._taken, 0, len(block)
            while i < n:
                taken, arrivals = clock.ordinary(stamps[i:])
                if taken:
                    refs.append(np.arange(first + i, first + i + taken))
                    times.append(arrivals)
                    kinds.append(np.full(taken, SAME))
                    i += taken
                for j in range(i, min(i + _PUSHED_AFTER_ANOMALY, n)):
                    add(clock.push(first + j, float(stamps[j]), functools.partial(block.where, j)))
                i = min(i + _PUSHED_AFTER_ANOMALY, n) if i < n else i
            self._taken += n
        if not refs:
            return np.zeros(0, np.int64), np.zeros(0), np.zeros(0, np.int64)
        return np.concatenate(refs), np.concatenate(times), np.concatenate(kinds)

    def _grow_pool(self, block: FrameBlock) -> None:
        """The frames not yet released, then `block`."""
        if self._pool is None or len(self._pool) == 0:
            self._pool, self._pool_first = block, self._taken
            return
        old = self._pool
        base = len(old)
        messages = dict(old.messages)
        messages.update({base + i: m for i, m in block.messages.items()})
        self._pool = _block(
            [np.concatenate([getattr(old, f), getattr(block, f)]) for f in _ARRAYS],
            messages=messages,
            unit=block.unit,
        )

    def _shrink_pool(self, released_upto: int) -> None:
        """Drop the pool's frames numbered below `released_upto`."""
        pool = self._pool
        cut = released_upto - self._pool_first
        if pool is None or cut <= 0:
            return
        self._pool = _block(
            [getattr(pool, f)[cut:] for f in _ARRAYS],
            messages={i - cut: m for i, m in pool.messages.items() if i >= cut},
            unit=pool.unit,
        )
        self._pool_first = released_upto

    # --- the steps ----------------------------------------------------------------------

    def run(self, blocks: Iterable[FrameBlock]) -> Iterator[StepResult]:
        """Every step, as run_frames yields them."""
        if self.store is None:
            raise TypeError("the columnar run needs a gateway built with store=ColumnStore")
        for block in blocks:
            self._grow_pool(block)
            refs, times, kinds = self._release(block)
            if refs.size:
                yield from self._batch(refs, times, kinds)
        refs, times, kinds = self._release(None)
        if refs.size:
            yield from self._batch(refs, times, kinds)
        if self.started:
            yield from self._piece(np.zeros(0, np.int64), np.zeros(0), final=True)

    def _batch(self, refs: np.ndarray, t: np.ndarray, kinds: np.ndarray) -> Iterator[StepResult]:
        pool = self._pool
        assert pool is not None
        rows = refs - self._pool_first
        frames = _take(pool, rows)
        starts = set(np.flatnonzero(kinds != SAME).tolist())
        bounds = sorted({0, len(rows), *starts})
        for a, b in itertools.pairwise(bounds):
            if a in starts:  # a new segment of the step clock
                if kinds[a] == RESTART:
                    self.gateway.reset()  # the store's slots cleared with the rest
                self.t0, self.k, self.started = float(t[a]), 0, True
            yield from self._piece(np.arange(a, b), t, frames=frames)
        self._shrink_pool(int(refs.max()) + 1 if refs.size else self._pool_first)

    def _piece(
        self,
        positions: np.ndarray,
        t: np.ndarray,
        frames: FrameBlock | None = None,
        final: bool = False,
    ) -> Iterator[StepResult]:
        """Frames `positions` of a batch, all in the current segment, and the steps they
        make run (with `final`, the last step of the log too)."""
        gateway, counts, store = self.gateway, self.gateway.counts, self.store
        assert store is not None
        tp = t[positions]
        kf = step_of_block(tp, self.t0, self.period, self.k) if tp.size else np.zeros(0, np.int64)
        k_lo = self.k
        k_hi = max(k_lo, int(kf[-1])) if kf.size else k_lo
        if final:
            k_hi += 1
        n_steps = k_hi - k_lo
        items: list[tuple[int, int, can.Message]] = []  # (step, position, message)
        rejected = np.zeros(n_steps + 1, dtype=np.int64)  # the last: after the steps
        updates: dict[str, list] = {name: [] for name in store.slots}
        if frames is not None and positions.size:
            self._frames(frames, positions, tp, kf - k_lo, items, rejected, updates)
        rejected[0] |= self.pending
        self.pending = int(rejected[n_steps]) if not final else 0
        steps = np.arange(k_lo, k_hi)
        deadlines = self.t0 + steps * self.period
        values = np.tile(np.array(_DEFAULTS, dtype=np.float64), (n_steps, 1))
        valid = np.zeros(n_steps, dtype=np.int64)
        stale_bits = np.zeros(n_steps, dtype=np.int64)
        for name, slot in store.slots.items():
            parts = updates[name]
            if parts:
                k_u = np.concatenate([p[0] for p in parts])
                order = np.argsort(k_u, kind="stable")
                k_u = k_u[order]
                val = np.concatenate([p[1] for p in parts])[order]
                stamp = np.concatenate([p[2] for p in parts])[order]
                sv = np.concatenate([p[3] for p in parts])[order]
                idx = np.searchsorted(k_u, steps - k_lo, side="right") - 1
                has = idx >= 0
                at = np.maximum(idx, 0)
                v_at = np.where(has, val[at], slot.value)
                s_at = np.where(has, stamp[at], slot.stamp)
                sv_at = np.where(has, sv[at], slot.sensor_valid)
                slot.value, slot.stamp = float(val[-1]), float(stamp[-1])
                slot.sensor_valid = bool(sv[-1])
            else:
                v_at = np.full(n_steps, slot.value)
                s_at = np.full(n_steps, slot.stamp)
                sv_at = np.full(n_steps, slot.sensor_valid)
            stale, valid_at, age = collect_block(
                slot, deadlines, v_at, s_at, sv_at, counts.went_stale
            )
            column = _FIELDS.index(name)
            values[:, column] = np.where(stale, _DEFAULTS[column], v_at)
            if slot.age_field is not None:
                age_column = _FIELDS.index(slot.age_field)
                values[:, age_column] = np.where(stale, _DEFAULTS[age_column], age)
            valid |= np.where(valid_at, slot.bit, 0)
            stale_bits |= np.where(stale, slot.bit, 0)
        store.load(values.tolist(), valid.tolist(), stale_bits.tolist())
        rejected_list = rejected.tolist()
        period, t0 = self.period, self.t0
        decoder = gateway.decoder
        item = 0
        for s in range(n_steps):
            while item < len(items) and items[item][0] <= s:
                _, pos, msg = items[item]
                gateway.on_frame(msg, float(t[pos]))
                item += 1
            bits = rejected_list[s]
            if bits:
                decoder.mark_rejected(self._names(bits))
            yield gateway.step(t0 + (k_lo + s) * period, period)
        for _, pos, msg in items[item:]:  # fed after the last step of this piece
            gateway.on_frame(msg, float(t[pos]))
        self.k = k_hi

    def _names(self, bits: int) -> list[str]:
        names = self._names_of.get(bits)
        if names is None:
            names = [name for name, bit in self.bits.items() if bits & bit]
            self._names_of[bits] = names
        return names

    def _frames(
        self,
        frames: FrameBlock,
        positions: np.ndarray,
        tp: np.ndarray,
        step: np.ndarray,
        items: list,
        rejected: np.ndarray,
        updates: dict[str, list],
    ) -> None:
        """Sort a piece's frames: columnar messages decoded, the rest to `items`, the
        unmapped plain ones counted. `step`: each frame's step, from the piece's first."""
        counts = self.gateway.counts
        ids = frames.arbitration_id[positions]
        key = ids + np.where(frames.extended[positions], 1 << 32, 0)
        special = np.zeros(positions.size, dtype=bool)
        if frames.messages:
            odd = np.array(sorted(frames.messages), dtype=np.int64)
            special = np.isin(positions, odd)
            for i in np.flatnonzero(special).tolist():
                # A classical payload over 8 bytes on a columnar message's ID fails its
                # length rule there, in order with the message's other frames: a rejected
                # frame widens the next counter's window (MessageState.unjudged).
                if int(key[i]) in self.columns and _long_classical(
                    frames.messages[int(positions[i])]
                ):
                    special[i] = False
        per_frame = special.copy()
        unique = np.unique(key[~special])
        unmapped = np.zeros(positions.size, dtype=bool)
        for k in unique.tolist():
            sel = (key == k) & ~special
            state = self.columns.get(k)
            if state is not None:
                self._columnar(
                    state, np.flatnonzero(sel), positions, frames, tp, step, rejected, updates
                )
            elif k in self.per_frame_keys:
                per_frame |= sel
            elif self.j1939 and k >= 1 << 32:
                state = self.gateway.decoder.state_of(k - (1 << 32), True)
                if state is not None:
                    per_frame |= sel
                else:
                    unmapped |= sel
            else:
                unmapped |= sel
        n_unmapped = int(np.count_nonzero(unmapped))
        if n_unmapped:
            counts.received += n_unmapped
            counts.ignored += n_unmapped
        for i in np.flatnonzero(per_frame).tolist():
            pos = int(positions[i])
            msg = frames.messages.get(pos)
            if msg is None:
                length = int(frames.length[pos])
                msg = can.Message(
                    timestamp=float(frames.stamp[pos]),
                    arbitration_id=int(frames.arbitration_id[pos]),
                    is_extended_id=bool(frames.extended[pos]),
                    data=frames.data[pos, :length].tobytes(),
                )
            items.append((int(step[i]), i, msg))
        # items hold the piece-relative index; the caller indexes the batch by position
        items[:] = [(s, int(positions[i]), m) for s, i, m in items]

    def _columnar(
        self,
        state: MessageState,
        sel: np.ndarray,
        positions: np.ndarray,
        frames: FrameBlock,
        tp: np.ndarray,
        step: np.ndarray,
        rejected: np.ndarray,
        updates: dict[str, list],
    ) -> None:
        rows = positions[sel]
        got = receive_block(state, tp[sel], frames.length[rows], frames.data[rows])
        for name, mask in got.rejected.items():
            if mask.any():
                np.bitwise_or.at(rejected, step[sel][mask], self.bits[name])
        for name, (mask, si, sensor_valid) in got.updates.items():
            if mask.any():
                updates[name].append((step[sel][mask], si[mask], tp[sel][mask], sensor_valid[mask]))


def _long_classical(msg: can.Message) -> bool:
    """A classical data frame whose payload is over 8 bytes (only a damaged log has one)."""
    return not (msg.is_error_frame or msg.is_remote_frame or msg.is_fd) and len(msg.data) > 8


_ARRAYS = ("stamp", "arbitration_id", "extended", "length", "data", "position")


def _block(arrays: list[np.ndarray], messages: dict[int, can.Message], unit: str) -> FrameBlock:
    """A FrameBlock of the `_ARRAYS` in their order."""
    stamp, arbitration_id, extended, length, data, position = arrays
    return FrameBlock(stamp, arbitration_id, extended, length, data, position, messages, unit)


def _take(block: FrameBlock, rows: np.ndarray) -> FrameBlock:
    """The frames `rows` of `block`, in that order (the messages renumbered)."""
    where = {int(r): i for i, r in enumerate(rows.tolist())} if block.messages else {}
    return _block(
        [getattr(block, f)[rows] for f in _ARRAYS],
        messages={where[r]: m for r, m in block.messages.items() if r in where},
        unit=block.unit,
    )


def run_blocks(
    gateway: Gateway, blocks: Iterable[FrameBlock], clock: LogClock
) -> Iterator[StepResult]:
    """The gateway's steps over a log's FrameBlocks, as `run_frames` over its frames."""
    return ColumnarRun(gateway, clock).run(blocks)
