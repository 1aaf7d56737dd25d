"""Any frames, any values, any time: nothing raises, every frame is counted exactly once,
and the estimators see only finite, plausible values.

Property tests (hypothesis) over the real decoder, store and step with the project DBC,
and with a DBC of IEEE float signals (the only way a frame can carry NaN or inf).
"""

from __future__ import annotations

import math

import can
import cantools
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rollcan.estimation import EstimatorBank
from rollcan.estimation.signals import AGE_FIELD, ALL_INPUTS, PLAUSIBLE_LIMIT, Input, Inputs
from rollcan.gateway import e2e
from rollcan.gateway.config import INPUT_FLAGS, config_from_dict, crc_byte_index, load_database
from rollcan.gateway.counts import Reject
from rollcan.gateway.input_frame_encoder import InputFrameEncoder
from rollcan.gateway.step import Gateway
from rollcan.gateway.store import SignalStore
from tests.gateway.scenario import left_turn

FD_LENGTHS = (12, 16, 20, 24, 32, 48, 64)


class CheckingBank(EstimatorBank):
    """The real bank, checking what it is given and what it gives back at every step."""

    def step(self, inputs: Inputs, dt: float):
        valid = int(inputs.valid)
        for name, flag in ((n, int(f)) for n, f in _FLAGS.items()):
            if valid & flag:
                value = getattr(inputs, name)
                assert math.isfinite(value) and abs(value) <= PLAUSIBLE_LIMIT[name], (name, value)
        states = super().step(inputs, dt)
        for name in states.__slots__:
            value = getattr(states, name)
            if isinstance(value, float) and name != "time_to_rollover":
                assert math.isfinite(value), (name, value)
        return states


_FLAGS = INPUT_FLAGS


_databases: dict = {}


def _db(path):
    """The parsed DBC at `path`, parsed once per session (read only here)."""
    if path not in _databases:
        _databases[path] = load_database(path)
    return _databases[path]


def _counts_partition(gw: Gateway) -> None:
    c = gw.counts
    assert c.received == c.decoded + c.ignored + c.error_frames + c.total_rejected()


class Sealer:
    """Payloads of the mapped messages with a correct CRC and the next alive counter."""

    def __init__(self, config) -> None:
        db = _db(config.dbc)
        self.messages = {}
        for m in config.inputs:
            message = db.get_message_by_name(m.message)
            counter = message.get_signal_by_name(m.counter_signal) if m.counter_signal else None
            crc = crc_byte_index(message, m.crc_signal) if m.crc_signal else None
            algorithm = e2e.crc_function(m.crc_algorithm) if m.crc_algorithm else None
            self.messages[m.message] = (message, counter, crc, algorithm, m.data_id)
        self.counters = dict.fromkeys(self.messages, 0)

    def seal(self, name: str, payload: bytes) -> bytes:
        _message, counter, crc, algorithm, data_id = self.messages[name]
        data = bytearray(payload)
        if counter is not None:  # little-endian in the project DBC
            value = int.from_bytes(data, "little")
            mask = ((1 << counter.length) - 1) << counter.start
            value = (value & ~mask) | ((self.counters[name] % 16) << counter.start)
            data = bytearray(value.to_bytes(len(data), "little"))
            self.counters[name] += 1
        if crc is not None:
            data = e2e.apply_crc(data, crc, algorithm, data_id)
        return bytes(data)


_KINDS = ("sealed", "sealed", "sealed", "mapped", "unmapped", "remote", "error", "fd", "time")
_KINDS += ("step", "step")
"""What `traffic` draws from: mostly well-formed frames, every kind of bad one, steps."""


@st.composite
def traffic(draw, config):
    """A list of ("frame", kind, msg, arrival) and ("step",) events, time increasing."""
    db = _db(config.dbc)
    mapped = sorted({m.message for m in config.inputs})
    ids = {name: db.get_message_by_name(name) for name in mapped}
    events = []
    t = 0.0
    for _ in range(draw(st.integers(1, 60))):
        t += draw(st.floats(0.0, 0.05))
        kind = draw(st.sampled_from(_KINDS))
        if kind == "step":
            events.append(("step", t))
            continue
        name = draw(st.sampled_from(mapped))
        message = ids[name]
        length = message.length
        if kind in ("mapped", "unmapped", "remote", "fd"):
            length = draw(st.one_of(st.integers(0, 8), st.sampled_from(FD_LENGTHS)))
        data = draw(st.binary(min_size=length, max_size=length))
        arbitration_id, extended = message.frame_id, bool(message.is_extended_frame)
        if kind == "unmapped":
            extended = draw(st.booleans())
            arbitration_id = draw(st.integers(0, 0x1FFFFFFF if extended else 0x7FF))
        msg = can.Message(
            timestamp=t,
            arbitration_id=arbitration_id,
            is_extended_id=extended,
            is_remote_frame=kind == "remote",
            is_error_frame=kind == "error",
            is_fd=kind == "fd" or len(data) > 8,
            bitrate_switch=draw(st.booleans()) if kind == "fd" else False,
            dlc=len(data),
            data=None if kind == "remote" else data,
            check=False,
        )
        arrival = t
        if kind == "time":
            arrival = draw(st.sampled_from([math.nan, math.inf, -math.inf]))
        events.append(("frame", kind, name, msg, arrival))
    return events


def _run(config, events) -> tuple[Gateway, list]:
    gw = Gateway(config, bank=CheckingBank(config.vehicle, config.estimator))
    sealer = Sealer(config)
    results = []
    last_step = -1.0
    for event in events:
        if event[0] == "step":
            if event[1] > last_step:
                results.append(gw.step(event[1]))
                last_step = event[1]
            continue
        _, kind, name, msg, arrival = event
        if kind in ("sealed", "time"):
            msg.data = bytearray(sealer.seal(name, bytes(msg.data)))
        gw.on_frame(msg, arrival)
        _counts_partition(gw)
    return gw, results


@pytest.mark.slow  # 200 examples, each building a Gateway
@settings(max_examples=200)
@given(st.data())
def test_any_traffic_is_counted_once_and_only_valid_values_reach_the_estimators(
    project_config, data
) -> None:
    events = data.draw(traffic(project_config))
    gw, results = _run(project_config, events)
    c = gw.counts
    frames = sum(1 for e in events if e[0] == "frame")
    assert c.received == frames
    kinds = [e[1] for e in events if e[0] == "frame"]
    assert c.error_frames == kinds.count("error")
    assert c.rejected[Reject.TIME] == kinds.count("time")
    # CAN FD frames on the mapped (classical) IDs are rejected as such, never decoded.
    mapped_ids = gw.mapped_ids()
    fd = [
        e[3]
        for e in events
        if e[0] == "frame" and e[1] != "time" and e[3].is_fd and not e[3].is_error_frame
    ]
    fd = [
        m
        for m in fd
        if not m.is_remote_frame and (m.arbitration_id, m.is_extended_id) in mapped_ids
    ]
    assert c.rejected[Reject.FD_NOT_MAPPED] == len(fd)
    # Only the sealed frames (right length, CRC, counter) can be decoded.
    assert c.decoded <= kinds.count("sealed") + kinds.count("mapped")
    for result in results:
        assert len(result.frames) == 3  # ROLLCAN_STATE, ROLLCAN_WARNING, ROLLCAN_ROAD
        assert not (result.faults & ~gw.mapped_inputs)


def test_sealed_random_payloads_reach_every_signal_check(project_config) -> None:
    """Random payloads with a good CRC and counter: the signal-level reasons show up.

    (Not `range`: the project DBC's ranges span each signal's raw range; test_decoder.py
    checks it with a DBC whose range is narrower.)
    """
    import random

    rng = random.Random(7)
    gw = Gateway(project_config, bank=CheckingBank(project_config.vehicle))
    sealer = Sealer(project_config)
    db = load_database(project_config.dbc)
    t = 0.0
    for _ in range(3000):
        name = rng.choice(sorted(sealer.messages))
        message = db.get_message_by_name(name)
        payload = bytes(rng.getrandbits(8) for _ in range(message.length))
        msg = can.Message(
            timestamp=t,
            arbitration_id=message.frame_id,
            is_extended_id=False,
            data=sealer.seal(name, payload),
        )
        gw.on_frame(msg, t)
        t += 0.002
        if rng.random() < 0.3:
            gw.step(t)
    reasons = {reason for (_name, reason) in gw.counts.signal_rejected}
    assert {Reject.IMPLAUSIBLE, Reject.SENSOR_INVALID} <= reasons
    assert gw.counts.decoded == 3000 and gw.counts.total_rejected() == 0


# --- a DBC with IEEE float signals: NaN and inf on the bus -------------------------------

FLOAT_DBC = """VERSION ""

NS_ :

BS_:

BU_: VEHICLE ROLLCAN

BO_ 256 IMU_FLOAT: 8 VEHICLE
 SG_ YawRateF : 0|32@1- (1,0) [0|0] "rad/s" ROLLCAN
 SG_ LatAccelF : 32|32@1- (1,0) [0|0] "m/s^2" ROLLCAN

SIG_VALTYPE_ 256 YawRateF : 1;
SIG_VALTYPE_ 256 LatAccelF : 1;
"""


@pytest.fixture(scope="module")
def float_config(tmp_path_factory):
    folder = tmp_path_factory.mktemp("float-dbc")
    (folder / "float.dbc").write_text(FLOAT_DBC)
    tables = {
        "yaw_rate": {"message": "IMU_FLOAT", "signal": "YawRateF", "period": 0.01},
        "ay_m": {"message": "IMU_FLOAT", "signal": "LatAccelF", "period": 0.01},
    }
    return config_from_dict({"dbc": "float.dbc", "inputs": tables}, "float.toml", folder)


_any_float = st.floats(width=32, allow_nan=True, allow_infinity=True)


@pytest.mark.slow  # 300 examples of up to 40 frames through a Gateway
@given(st.lists(st.tuples(_any_float, _any_float), min_size=1, max_size=40))
def test_non_finite_and_huge_float_signals_never_reach_the_estimators(float_config, values):
    db = cantools.database.load_file(str(float_config.dbc))
    message = db.get_message_by_name("IMU_FLOAT")
    gw = Gateway(float_config, bank=CheckingBank(float_config.vehicle, float_config.estimator))
    for k, (yaw, ay) in enumerate(values):
        data = message.encode({"YawRateF": yaw, "LatAccelF": ay}, strict=False)
        gw.on_frame(can.Message(arbitration_id=256, is_extended_id=False, data=data), k * 0.01)
        result = gw.step(k * 0.01 + 0.005)
        for name, value in (("yaw_rate", yaw), ("ay_m", ay)):
            # A rejected value leaves the last good one in use (until it times out).
            if math.isfinite(value) and abs(value) <= PLAUSIBLE_LIMIT[name]:
                assert result.inputs.valid & _FLAGS[name]
                assert getattr(result.inputs, name) == value
            else:
                assert result.faults & _FLAGS[name]
    c = gw.counts
    assert c.received == c.decoded == len(values)
    not_finite = sum(not math.isfinite(v) for pair in values for v in pair)
    implausible = sum(
        math.isfinite(v) and abs(v) > PLAUSIBLE_LIMIT[n]
        for yaw, ay in values
        for n, v in (("yaw_rate", yaw), ("ay_m", ay))
    )
    by_reason = {}
    for (_name, reason), n in c.signal_rejected.items():
        by_reason[reason] = by_reason.get(reason, 0) + n
    assert by_reason.get(Reject.NOT_FINITE, 0) == not_finite
    assert by_reason.get(Reject.IMPLAUSIBLE, 0) == implausible


# --- the store and the bank on their own ---------------------------------------------------


@given(
    st.lists(
        st.tuples(
            st.sampled_from(sorted(_FLAGS)),
            st.floats(allow_nan=True, allow_infinity=True),
            st.booleans(),
            st.floats(-10.0, 10.0),
        ),
        max_size=30,
    ),
    st.floats(allow_nan=True, allow_infinity=True),
)
def test_the_store_marks_valid_only_fresh_finite_sensor_valid_values(
    project_config, updates, now
) -> None:
    from rollcan.gateway.counts import Counts

    store = SignalStore(project_config.inputs, Counts())
    last = {}
    for name, value, sensor_valid, stamp in updates:
        store.update(name, value, sensor_valid, stamp)
        last[name] = (value, sensor_valid, stamp)
    timeouts = {m.name: m.timeout for m in project_config.inputs}
    inputs, stale = store.snapshot(now)
    for name, flag in _FLAGS.items():
        valid = bool(inputs.valid & flag)
        if name not in last:
            assert not valid and stale & flag
            continue
        value, sensor_valid, stamp = last[name]
        fresh = now - stamp <= timeouts[name]  # False for NaN
        assert valid == (fresh and sensor_valid and math.isfinite(value))
        assert bool(stale & flag) == (not fresh)
        if name in AGE_FIELD:  # a fresh sample's age is the snapshot's time less its own
            age = getattr(inputs, AGE_FIELD[name])
            assert age == (now - stamp if fresh else 0.0)


_input_values = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(-200.0, 200.0),
    st.sampled_from([0.0, -0.0, 1e-300, 5.0, -5.0, 150.0]),
)


@st.composite
def inputs(draw) -> Inputs:
    values = {name: draw(_input_values) for name in _FLAGS}
    return Inputs(**values, valid=Input(draw(st.integers(0, int(ALL_INPUTS)))))


@given(
    st.lists(
        st.tuples(
            inputs(),
            st.one_of(st.floats(1e-6, 0.05), st.floats(0.05, 1e9), st.just(0.01)),
        ),
        min_size=1,
        max_size=60,
    )
)
def test_the_bank_takes_any_inputs_and_any_step_and_stays_finite(project_config, steps) -> None:
    bank = EstimatorBank(project_config.vehicle, project_config.estimator)
    for snapshot, dt in steps:
        states = bank.step(snapshot, dt)
        for name in states.__slots__:
            value = getattr(states, name)
            if isinstance(value, float) and name != "time_to_rollover":
                assert math.isfinite(value), (name, value)
        assert states.restarted == (dt > project_config.estimator.max_dt)
    for kf in (bank.e1.kf, bank.e3.kf, bank.e5.kf, bank.e2.kf):
        _assert_spd(kf.P)


def _assert_spd(packed: tuple[float, ...]) -> None:
    import numpy as np

    from rollcan.estimation.kalman import unpacked

    n = {3: 2, 10: 4}[len(packed)]
    P = unpacked(packed, n)
    assert np.all(np.isfinite(P))
    assert np.min(np.linalg.eigvalsh(P)) > 0.0


# --- the reproductions ---------------------------------------------------------------------


@pytest.fixture
def encoder(project_config) -> InputFrameEncoder:
    return InputFrameEncoder(load_database(project_config.dbc), project_config.inputs)


def _frames_with(project_config, **values) -> list[can.Message]:
    """One frame per mapped message carrying a left turn with some values replaced (SI)."""
    db = load_database(project_config.dbc)
    turn = left_turn(2.0)
    for name, value in values.items():
        setattr(turn, name, value)
    return InputFrameEncoder(db, project_config.inputs).encode_all(turn, 0.0)


@pytest.mark.parametrize(
    ("field", "value"),
    [("yaw_rate", math.radians(300.0)), ("delta_f", math.radians(3000.0) / 16.0)],
)
def test_implausible_values_inside_the_dbc_range_are_counted(project_config, field, value):
    """300 deg/s of yaw rate, 3000 deg of handwheel: in the DBC range, beyond any car."""
    gw = Gateway(project_config)
    for frame in _frames_with(project_config, **{field: value}):
        gw.on_frame(frame, 0.0)
    result = gw.step(0.001)
    assert gw.counts.signal_rejected == {(field, Reject.IMPLAUSIBLE): 1}
    assert not result.inputs.valid & _FLAGS[field]
    assert result.faults == _FLAGS[field]  # and flagged in the warning frame


def test_a_can_fd_frame_on_a_mapped_id_is_rejected_not_decoded(project_config) -> None:
    gw = Gateway(project_config)
    for frame in _frames_with(project_config):
        frame.is_fd = True
        gw.on_frame(frame, 0.0)
    assert gw.counts.rejected == {Reject.FD_NOT_MAPPED: 4} and gw.counts.decoded == 0


def test_a_nan_arrival_time_is_rejected_and_the_input_goes_stale(project_config) -> None:
    gw = Gateway(project_config)
    for frame in _frames_with(project_config):
        gw.on_frame(frame, math.nan)
    result = gw.step(10.0)
    assert gw.counts.rejected == {Reject.TIME: 4}
    assert result.inputs.valid == 0 and result.faults == gw.mapped_inputs
    with pytest.raises(ValueError, match="finite"):
        gw.step(math.nan)


_STEERING: dict[int, tuple] = {}


def _steering(max_delta: int) -> tuple:
    """(config with STEERING's max_delta_counter, STEERING, a frame's values, its CRC)."""
    if max_delta not in _STEERING:
        config = config_from_dict(
            {"messages": {"STEERING": {"max_delta_counter": max_delta}}}, "test", base_dir="."
        )
        encoder = InputFrameEncoder(_db(config.dbc), config.inputs)
        message = _db(config.dbc).get_message_by_name("STEERING")
        values = message.decode(encoder.encode(left_turn(2.0), 0.0, "STEERING").data)
        _STEERING[max_delta] = (config, message, values, encoder.protection("STEERING"))
    return _STEERING[max_delta]


def _steering_log(max_delta: int, events) -> list[tuple[float, can.Message]]:
    """STEERING frames (arrival s, frame) whose counter moves by each event's step, the
    CRC right unless the event says "crc", the payload cut to 5 bytes for "dlc"."""
    _config, message, values, protection = _steering(max_delta)
    frames, counter, t = [], 0, 0.0
    for step, fault, gap in events:
        counter, t = (counter + step) % 16, t + gap
        payload = message.encode({**values, "STEERING_COUNTER": counter})
        data = bytearray(protection.apply(payload, counter))
        if fault == "crc":
            data[0] ^= 0x5A
        elif fault == "dlc":
            data = data[:5]
        msg = can.Message(arbitration_id=message.frame_id, is_extended_id=False, data=data)
        frames.append((t, msg))
    return frames


_COUNTER_EVENTS = st.lists(
    st.tuples(
        st.sampled_from([1, 1, 1, 0, 2, 3, 4, 9]),  # the counter's step from the frame before
        st.sampled_from([None, None, "crc", "dlc"]),
        st.sampled_from([0.01, 0.01, 0.03, 0.2]),  # s; 0.2 is past STEERING's 50 ms timeout
    ),
    min_size=1,
    max_size=40,
)


@settings(max_examples=100)
@given(
    max_delta=st.sampled_from([1, 3]),
    events=_COUNTER_EVENTS,
    in_sequence=st.booleans(),
    batch=st.integers(1, 40),
)
def test_the_counter_rule_is_one_frame_by_frame_through_cantools_and_in_columns(
    max_delta, events, in_sequence, batch
) -> None:
    """The per-frame rules (with the Unpacker and with cantools' decode) and their block
    form (in batches of `batch` frames) give each frame the same verdict and end in the
    same state; a sender stepping by 1 loses exactly its bad frames."""
    from rollcan.gateway.counts import Counts
    from rollcan.gateway.input_decoder import InputDecoder
    from rollcan.gateway.receive_rules import FRAME_REASONS, receive_block

    if in_sequence:
        events = [(1, fault, 0.01) for _step, fault, _gap in events]
    config = _steering(max_delta)[0]
    log = _steering_log(max_delta, events)
    decoders = {
        name: InputDecoder(_db(config.dbc), config.inputs, Counts())
        for name in ("frames", "cantools", "columns")
    }
    states = {
        name: next(s for s in decoder.states if s.name == "STEERING")
        for name, decoder in decoders.items()
    }
    states["cantools"].unpack = None  # the per-frame rules on cantools' decode
    verdicts: dict[str, list] = {name: [] for name in decoders}
    for name in ("frames", "cantools"):
        decoder = decoders[name]
        for t, msg in log:
            before = dict(decoder.counts.rejected)
            decoder.decode(msg, t)
            new = [r for r, n in decoder.counts.rejected.items() if n != before.get(r, 0)]
            verdicts[name].append(new[0] if new else None)
    for a in range(0, len(log), batch):
        part = log[a : a + batch]
        got = receive_block(
            states["columns"],
            np.array([t for t, _ in part]),
            np.array([len(m.data) for _, m in part]),
            np.array([list(m.data) + [0] * (8 - len(m.data)) for _, m in part], dtype=np.uint8),
        )
        verdicts["columns"] += [FRAME_REASONS.get(int(r)) for r in got.reason]
    assert verdicts["frames"] == verdicts["cantools"] == verdicts["columns"]
    reference = decoders["frames"].counts
    for name in ("cantools", "columns"):
        counts = decoders[name].counts
        assert counts.rejected == reference.rejected
        assert counts.counter_jumps == reference.counter_jumps
        assert counts.decoded == reference.decoded
        state, ref = states[name], states["frames"]
        assert (state.last_counter, state.last_stamp, state.unjudged) == (
            ref.last_counter,
            ref.last_stamp,
            ref.unjudged,
        )
    if in_sequence:  # only bad frames lost
        faults = {"crc": Reject.CRC, "dlc": Reject.DLC}
        assert verdicts["frames"] == [faults.get(fault) for _step, fault, _gap in events]
        assert not reference.counter_jumps
