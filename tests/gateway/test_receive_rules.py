"""The receive rules' two forms agree: the per-frame one (live, `replay --per-frame`) and
the block one (the columnar replay), driven with the same random frames.

Frames of several messages interleaved (the project car, with max_delta_counter 1 and 3,
and the example cars' messages the block form takes: big-endian signals, CRC-8 AUTOSAR,
VW's data IDs by counter, sign signals, messages without counter or checksum): good
ones, bad checksums, short and long payloads, counters repeated and jumping, random
payloads (values out of range, implausible, sensor-invalid), gaps that make inputs stale
and make the counter resynchronise, frames stamped on step deadlines. The per-frame side
is InputDecoder.decode and the SignalStore stepped as run_frames steps it; the block side
is receive_block over random batches, then the steps' slots and collect_block, as the
columnar run does. Every frame's verdict, every input's value, sensor-valid flag and
rejection, the counts, the counter state, every step's staleness, validity, value and
age, and the step each frame belongs to must be the same.
"""

from __future__ import annotations

import itertools
import math
import struct
from collections import Counter
from functools import cache

import can
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from rollcan.estimation.signals import Input, Inputs
from rollcan.gateway.checksums import Field
from rollcan.gateway.config import config_from_dict, load_config, load_database
from rollcan.gateway.counts import Counts
from rollcan.gateway.input_decoder import InputDecoder
from rollcan.gateway.input_frame_encoder import InputFrameEncoder
from rollcan.gateway.receive_rules import (
    FRAME_REASONS,
    InputRule,
    block_problem,
    collect_block,
    receive_block,
    step_of,
    step_of_block,
)
from rollcan.gateway.store import SignalStore
from rollcan.resources import checkout_root

CARS = ("project", "project-delta3", "foreign_car", "vw_mqb", "toyota_tss2")


@cache
def _car(name: str):
    """(config, db, encoder, names of the messages the block form takes)."""
    root = checkout_root() / "examples"
    if name == "project":
        config = load_config(None)
    elif name == "project-delta3":
        messages = ("STEERING", "WHEEL_SPEEDS", "IMU_YAW_ACCEL", "IMU_ROLL")
        config = config_from_dict(
            {"messages": {m: {"max_delta_counter": 3} for m in messages}}, "test", root
        )
    elif name == "foreign_car":
        config = load_config(root / "foreign_car" / "rollcan.toml")
    else:
        config = load_config(root / "cars" / name / "rollcan.toml")
    db = load_database(config.dbc)
    decoder = InputDecoder(db, config.inputs, Counts())
    blocks = tuple(s.name for s in decoder.states if block_problem(s) is None)
    assert blocks
    return config, db, InputFrameEncoder(db, config.inputs), blocks


def _bits(x: float) -> bytes:
    return struct.pack("<d", x)


def _same(a: float, b: float) -> bool:
    """The same float to the bit (NaN alike)."""
    return _bits(float(a)) == _bits(float(b)) or (math.isnan(a) and math.isnan(b))


GAPS = (0.0, 0.0, 0.001, 0.001, 0.001, 0.002, 0.002, 0.002, 0.003, 0.003)
GAPS += (0.004, 0.004, 0.005, 0.005, 0.01, 0.01, 0.01, 0.02, 0.07, 0.6)
"""s between frames: mostly within a period (a message's next frame then comes well
inside the counter's resync time), a period (frames on deadlines), and now and then past
the inputs' timeouts (50 and 100 ms) and a message's counter resync."""


@st.composite
def traffic(draw, car: str):
    """[(message name, arrival s, payload)] in time order, and the step clock's t0."""
    config, db, encoder, names = _car(car)
    states = {s.name: s for s in InputDecoder(db, config.inputs, Counts()).states}
    counters = dict.fromkeys(names, draw(st.integers(0, 15)))
    t0 = draw(st.sampled_from([0.0, 1.7e9, 12.345]))
    t = t0
    frames = []
    for _ in range(draw(st.integers(1, 50))):
        name = draw(st.sampled_from(names))
        message, state = db.get_message_by_name(name), states[name]
        t += draw(st.sampled_from(GAPS))
        kind = draw(st.sampled_from(["encoded", "encoded", "random", "flipped"]))
        if kind == "random":
            data = bytearray(draw(st.binary(min_size=message.length, max_size=message.length)))
        else:
            inputs = Inputs(
                delta_f=draw(st.floats(-0.6, 0.6)),
                wheel_fl=draw(st.floats(0.0, 60.0)),
                wheel_fr=draw(st.floats(0.0, 60.0)),
                wheel_rl=draw(st.floats(0.0, 60.0)),
                wheel_rr=draw(st.floats(0.0, 60.0)),
                yaw_rate=draw(st.floats(-1.5, 1.5)),
                ay_m=draw(st.floats(-12.0, 12.0)),
                ax_m=draw(st.floats(-12.0, 12.0)),
                roll_rate=draw(st.floats(-1.0, 1.0)),
            )
            inputs.valid = Input(draw(st.integers(0, 0x1FF)))
            data = bytearray(encoder.encode(inputs, t, name).data)
            if kind == "flipped":  # a value beyond its DBC range or plausibility, a valid bit
                i = draw(st.integers(0, message.length - 1))
                data[i] ^= draw(st.integers(1, 255))
        if state.counter is not None:
            counters[name] += draw(st.sampled_from([1, 1, 1, 1, 0, 2, 3, 4, 7]))
            field = next(f for f in state.unpack.fields if f[0] == state.counter)
            _name, big, shift, mask, *_ = field
            counter = counters[name] % state.counter_modulo
            data = Field(shift, mask.bit_length(), big, message.length).write(data, counter)
        else:
            counter = 0
        if state.protection is not None:
            data = state.protection.apply(data, counter)
        fault = draw(st.sampled_from([None, None, None, None, "crc", "short", "long"]))
        if fault == "crc" and state.protection is not None:
            data[state.protection.byte] ^= draw(st.integers(1, 255))
        elif fault == "short":
            data = data[: draw(st.integers(0, message.length - 1))]
        elif fault == "long":  # over 8 bytes: a classical frame only a damaged log holds
            data += bytes(draw(st.integers(1, 10 - message.length)))
        frames.append((name, t, bytes(data)))
    return frames, t0


def _per_frame(car: str, frames, t0: float, period: float):
    """The per-frame form: each frame's (verdict, values, rejected inputs), the steps'
    snapshots (as run_frames takes them) and each frame's step."""
    config, db, _encoder, _names = _car(car)
    counts = Counts()
    decoder = InputDecoder(db, config.inputs, counts)
    store = SignalStore(config.inputs, counts, decoder.states)
    by_name = {s.name: s for s in decoder.states}
    out, snapshots, steps = [], [], []
    k = 0
    for name, t, data in frames:
        message = by_name[name].message
        due = step_of(t, t0, period, k)
        while k < due:
            snapshots.append(store.snapshot(t0 + k * period))
            k += 1
        steps.append(due)
        before = Counter(counts.rejected)
        msg = can.Message(
            arbitration_id=message.frame_id,
            is_extended_id=bool(message.is_extended_frame),
            data=data,
            check=False,
        )
        values = decoder.decode(msg, t)
        for value in values:  # as Gateway.on_frame stores them
            store.update(value.name, value.value, value.sensor_valid, t)
        new = [reason for reason, n in counts.rejected.items() if n != before[reason]]
        assert len(new) <= 1
        out.append((new[0] if new else None, values, decoder.take_rejected()))
    snapshots.append(store.snapshot(t0 + k * period))
    return out, snapshots, steps, counts, by_name


def _blocks(car: str, frames, cuts: list[int]):
    """The block form over the same frames, cut into batches at `cuts` (each batch's
    frames of a message received as one block, as the columnar run does per piece)."""
    config, db, _encoder, _names = _car(car)
    counts = Counts()
    decoder = InputDecoder(db, config.inputs, counts)
    by_name = {s.name: s for s in decoder.states}
    reasons: dict[int, int] = {}
    rejected: dict[int, set[str]] = {}
    updates: dict[int, dict[str, tuple[bool, float, bool]]] = {}
    bounds = sorted({0, len(frames), *(c for c in cuts if 0 < c < len(frames))})
    for a, b in itertools.pairwise(bounds):
        for name in dict.fromkeys(f[0] for f in frames[a:b]):
            rows = [i for i in range(a, b) if frames[i][0] == name]
            data = np.zeros((len(rows), 8), dtype=np.uint8)
            for j, i in enumerate(rows):
                payload = frames[i][2][:8]
                data[j, : len(payload)] = list(payload)
            got = receive_block(
                by_name[name],
                np.array([frames[i][1] for i in rows]),
                np.array([len(frames[i][2]) for i in rows]),
                data,
            )
            for j, i in enumerate(rows):
                reasons[i] = int(got.reason[j])
                rejected[i] = {n for n, mask in got.rejected.items() if mask[j]}
                updates[i] = {
                    n: (bool(mask[j]), float(si[j]), bool(valid[j]))
                    for n, (mask, si, valid) in got.updates.items()
                }
    return reasons, rejected, updates, counts, by_name


def _compare_frames(frames, per_frame, blocks) -> None:
    out, _snapshots, _steps, counts, states = per_frame
    reasons, rejected, updates, block_counts, block_states = blocks
    for i, (name, _t, data) in enumerate(frames):
        verdict, values, touched = out[i]
        assert verdict == FRAME_REASONS.get(reasons[i]), (i, name)
        assert touched == rejected[i], (i, name)
        stored = {v.name: v for v in values}
        for input_name, (mask, si, valid) in updates[i].items():
            assert mask == (input_name in stored), (i, input_name)
            if mask:
                assert _same(stored[input_name].value, si), (i, input_name)
                assert stored[input_name].sensor_valid == valid, (i, input_name)
        state = states[name]
        if len(data) == state.length:  # every decoded signal, not only the inputs'
            assert state.unpack is not None
            one = state.unpack(data)
            many = state.unpack.block(np.frombuffer(data, dtype=np.uint8)[None, :])
            assert all(_same(one[k], many[k][0]) for k in one), name
    for field in ("received", "decoded", "ignored"):
        assert getattr(counts, field) == getattr(block_counts, field), field
    for field in ("rejected", "signal_rejected", "counter_jumps", "decoded_by_message"):
        assert +getattr(counts, field) == +getattr(block_counts, field), field
    for name, state in states.items():
        other = block_states[name]
        assert (state.last_counter, state.last_stamp, state.unjudged) == (
            other.last_counter,
            other.last_stamp,
            other.unjudged,
        ), name


def _compare_steps(frames, t0: float, period: float, per_frame, blocks) -> None:
    _out, snapshots, steps, counts, _states = per_frame
    _reasons, _rejected, updates, _counts, block_states = blocks
    t = np.array([f[1] for f in frames])
    assert step_of_block(t, t0, period, 0).tolist() == steps
    n_steps = len(snapshots)
    deadlines = t0 + np.arange(n_steps) * period
    went_stale: Counter[str] = Counter()
    frame_step = np.array(steps)
    for state in block_states.values():
        for input_name, slot in state.slots.items():
            rows = [i for i in range(len(frames)) if updates.get(i, {}).get(input_name, (0,))[0]]
            k_u = frame_step[rows] if rows else np.zeros(0, dtype=np.int64)
            # each step's slot: the last value stored by a frame fed before it
            idx = np.searchsorted(k_u, np.arange(n_steps), side="right") - 1
            has = idx >= 0
            at = np.maximum(idx, 0)
            pick = np.array([updates[i][input_name][1] for i in rows] or [0.0])
            valid = np.array([updates[i][input_name][2] for i in rows] or [False])
            value = np.where(has, pick[at], slot.value)
            stamp = np.where(has, t[rows][at] if rows else 0.0, slot.stamp)
            sensor_valid = np.where(has, valid[at], slot.sensor_valid)
            stale, ok, age = collect_block(slot, deadlines, value, stamp, sensor_valid, went_stale)
            bit = slot.bit
            for k, (inputs, stale_flags) in enumerate(snapshots):
                assert bool(int(stale_flags) & bit) == bool(stale[k]), (input_name, k)
                assert bool(int(inputs.valid) & bit) == bool(ok[k]), (input_name, k)
                if not stale[k]:
                    assert _same(getattr(inputs, input_name), value[k]), (input_name, k)
                    if slot.age_field is not None:
                        assert _same(getattr(inputs, slot.age_field), age[k]), (input_name, k)
    assert +went_stale == +counts.went_stale


@settings(max_examples=150, deadline=None)
@given(data=st.data(), car=st.sampled_from(CARS))
def test_per_frame_and_block_rules_agree_on_every_frame_and_step(data, car) -> None:
    frames, t0 = data.draw(traffic(car))
    cuts = data.draw(st.lists(st.integers(1, max(1, len(frames) - 1)), max_size=12))
    period = _car(car)[0].period
    per_frame = _per_frame(car, frames, t0, period)
    blocks = _blocks(car, frames, cuts)
    _compare_frames(frames, per_frame, blocks)
    _compare_steps(frames, t0, period, per_frame, blocks)


@settings(max_examples=300, deadline=None)
@given(
    t0=st.floats(-1e9, 2e9, allow_nan=False),
    period=st.sampled_from([0.01, 0.001, 1 / 3, 0.02, 0.1]),
    offsets=st.lists(
        st.one_of(st.integers(0, 5000).map(float), st.floats(0.0, 5000.0)), min_size=1
    ),
    k=st.integers(0, 10),
)
def test_the_step_of_a_frame_is_the_same_in_both_forms(t0, period, offsets, k) -> None:
    """On deadlines to the bit (whole multiples of the period) and anywhere between."""
    t = np.array(sorted(t0 + x * period for x in offsets))
    per_frame = []
    step = k
    for arrival in t.tolist():
        step = step_of(arrival, t0, period, step)
        per_frame.append(step)
    assert step_of_block(t, t0, period, k).tolist() == per_frame


def test_input_rules_are_named() -> None:
    config, db, _encoder, _names = _car("project")
    decoder = InputDecoder(db, config.inputs, Counts())
    rule = next(r for s in decoder.states for r in s.inputs if r.name == "yaw_rate")
    assert isinstance(rule, InputRule) and rule.valid_signal == "YawRateValid"
    assert rule.plausible > 0 and rule.lo is not None and rule.hi is not None
