"""Input checks: every frame counted once, bad frames rejected by reason and not used."""

from __future__ import annotations

import can
import numpy as np
import pytest

from rollcan.estimation.signals import Input
from rollcan.gateway.config import config_from_dict, load_database
from rollcan.gateway.counts import Counts, Reject, summary
from rollcan.gateway.input_frame_encoder import InputFrameEncoder
from rollcan.gateway.receive_rules import FRAME_REASONS, receive_block
from rollcan.gateway.step import Gateway
from rollcan.vehicle import ConfigError
from tests.gateway.scenario import left_turn


def _std(arbitration_id: int, data: bytes | bytearray) -> can.Message:
    """An 11-bit data frame (python-can's Message defaults to a 29-bit ID)."""
    return can.Message(arbitration_id=arbitration_id, is_extended_id=False, data=data)


@pytest.fixture
def gw(project_config) -> Gateway:
    return Gateway(project_config)


@pytest.fixture
def encoder(project_config) -> InputFrameEncoder:
    return InputFrameEncoder(load_database(project_config.dbc), project_config.inputs)


def test_good_frames_are_decoded_to_si(gw, encoder) -> None:
    for frame in encoder.encode_all(left_turn(2.0), 0.0):
        gw.on_frame(frame, 0.0)
    result = gw.step(0.001)
    assert gw.counts.received == 4 and gw.counts.decoded == 4 and gw.counts.total_rejected() == 0
    assert result.inputs.valid == Input(511)
    assert result.faults == 0
    assert result.inputs.yaw_rate == pytest.approx(left_turn(2.0).yaw_rate, abs=1e-4)
    assert result.inputs.wheel_fr == pytest.approx(15.15, abs=0.01)
    assert result.inputs.delta_f == pytest.approx(0.05, abs=1e-4)


def test_bad_crc_is_counted_and_ignored(gw, encoder) -> None:
    for frame in encoder.encode_all(left_turn(2.0), 0.0):
        gw.on_frame(frame, 0.0)
    turn = left_turn(2.0)
    turn.roll_rate = 0.5
    bad = bytearray(encoder.encode(turn, 0.01, "IMU_ROLL").data)
    bad[0] ^= 0x01  # a corrupted CRC byte
    gw.on_frame(_std(305, bad), 0.01)
    assert gw.counts.rejected == {Reject.CRC: 1}
    assert gw.counts.decoded == 4
    result = gw.step(0.015)
    # still the last good value (to the DBC's 0.01 deg/s)
    assert result.inputs.roll_rate == pytest.approx(left_turn(2.0).roll_rate, abs=2e-4)
    assert result.faults == Input.ROLL_RATE  # flagged for the step that saw the bad frame
    # The next frame's counter steps over the corrupt one's: that frame was received, so
    # the step of 2 is no counter fault (nor frames lost) and the new value is used.
    gw.on_frame(encoder.encode(turn, 0.02, "IMU_ROLL"), 0.02)
    assert gw.counts.rejected == {Reject.CRC: 1} and not gw.counts.counter_jumps
    result = gw.step(0.025)
    assert result.faults == 0
    assert result.inputs.roll_rate == pytest.approx(0.5, abs=1e-3)
    for frame in encoder.encode_all(turn, 0.03):
        gw.on_frame(frame, 0.03)
    result = gw.step(0.035)
    assert result.faults == 0
    assert result.inputs.roll_rate == pytest.approx(0.5, abs=1e-3)


def test_bad_dlc_is_counted_and_ignored(gw, encoder) -> None:
    frame = encoder.encode(left_turn(2.0), 0.0, "IMU_YAW_ACCEL")
    short = _std(frame.arbitration_id, frame.data[:7])
    gw.on_frame(short, 0.0)
    assert gw.counts.rejected == {Reject.DLC: 1}
    assert gw.counts.decoded == 0
    result = gw.step(0.01)
    assert not result.inputs.valid & (Input.YAW_RATE | Input.LAT_ACCEL | Input.LONG_ACCEL)
    assert result.faults & Input.YAW_RATE


def test_counter_skip_and_repeat_rejected_then_resynchronised(gw, encoder) -> None:
    frames = [encoder.encode(left_turn(2.0), k * 0.01, "STEERING") for k in range(6)]
    gw.on_frame(frames[0], 0.00)
    gw.on_frame(frames[2], 0.01)  # skipped one: rejected
    gw.on_frame(frames[3], 0.02)  # follows the one seen: accepted
    gw.on_frame(frames[3], 0.03)  # repeated: rejected
    assert gw.counts.rejected == {Reject.COUNTER: 1, Reject.COUNTER_REPEATED: 1}
    assert gw.counts.decoded == 2
    # After a silence longer than the timeout, any counter value restarts the sequence.
    gw.on_frame(frames[0], 1.0)
    assert gw.counts.rejected == {Reject.COUNTER: 1, Reject.COUNTER_REPEATED: 1}
    assert gw.counts.decoded == 3


def test_unmapped_and_error_frames_are_counted(gw) -> None:
    gw.on_frame(can.Message(arbitration_id=0x7FF, data=bytes(8), is_extended_id=False), 0.0)
    gw.on_frame(can.Message(arbitration_id=194, data=bytes(8), is_extended_id=True), 0.0)
    gw.on_frame(can.Message(is_error_frame=True), 0.0)
    c = gw.counts
    assert (c.received, c.ignored, c.error_frames, c.decoded) == (3, 2, 1, 0)
    assert gw.step(0.0).bus_fault  # an error frame sets FaultBus


def test_sensor_invalid_bit_and_range(gw, encoder) -> None:
    motion = left_turn(2.0)
    motion.valid &= ~Input.ROLL_RATE
    gw.on_frame(encoder.encode(motion, 0.0, "IMU_ROLL"), 0.0)
    assert gw.counts.signal_rejected == {("roll_rate", Reject.SENSOR_INVALID): 1}
    result = gw.step(0.005)
    assert not result.inputs.valid & Input.ROLL_RATE
    assert result.faults & Input.ROLL_RATE


def test_counts_add_up(gw, encoder) -> None:
    """received = decoded + ignored + error frames + rejected, whatever arrives."""
    frames = [f for k in range(20) for f in encoder.encode_all(left_turn(k * 0.01), k * 0.01)]
    for i, f in enumerate(frames):
        data = bytearray(f.data)
        if i % 7 == 3:
            data[1] ^= 0x80
        if i % 11 == 5:
            data = data[:3]
        gw.on_frame(_std(f.arbitration_id, data), 0)
    c = gw.counts
    assert c.received == len(frames)
    assert c.received == c.decoded + c.ignored + c.error_frames + c.total_rejected()
    assert c.rejected[Reject.DLC] > 0 and c.rejected[Reject.CRC] > 0


MAX_DELTA_COUNTERS = [0, 1, 1, 3, 6, 10, 11, 14, 1]
"""STEERING's alive counter (4 bits), frame by frame, with max_delta_counter = 3."""
MAX_DELTA_VERDICTS = [None, None, Reject.COUNTER_REPEATED, None, None, Reject.COUNTER, None,
                      None, None]  # fmt: skip
"""AUTOSAR's outcomes: OK, OK, REPEATED, OKSOMELOST (+2), OKSOMELOST (+3), WRONGSEQUENCE
(+4), OK (+1 from the frame seen last), OKSOMELOST (+3), OKSOMELOST (+3 across the wrap)."""


def _steering_frames(config, counters: list[int]) -> list[can.Message]:
    """STEERING frames of a left turn with the given alive counters, each CRC right."""
    encoder = InputFrameEncoder(load_database(config.dbc), config.inputs)
    db = load_database(config.dbc)
    message = db.get_message_by_name("STEERING")
    protection = encoder.protection("STEERING")
    assert protection is not None
    frames = []
    for k, counter in enumerate(counters):
        frame = encoder.encode(left_turn(2.0), k * 0.01, "STEERING")
        values = message.decode(frame.data, decode_choices=False)
        data = message.encode({**values, "STEERING_COUNTER": counter}, strict=False)
        frame.data = protection.apply(data, counter)
        frames.append(frame)
    return frames


def test_max_delta_counter_repeated_within_and_beyond_each_counted_by_reason(tmp_path) -> None:
    config = config_from_dict(
        {"messages": {"STEERING": {"max_delta_counter": 3}}}, "test", base_dir=tmp_path
    )
    gw = Gateway(config)
    frames = _steering_frames(config, MAX_DELTA_COUNTERS)
    verdicts = []
    for k, frame in enumerate(frames):
        before = dict(gw.counts.rejected)
        gw.on_frame(frame, k * 0.01)
        new = {r for r, n in gw.counts.rejected.items() if n != before.get(r, 0)}
        verdicts.append(new.pop() if new else None)
    assert verdicts == MAX_DELTA_VERDICTS
    assert gw.counts.rejected == {Reject.COUNTER_REPEATED: 1, Reject.COUNTER: 1}
    assert gw.counts.counter_jumps == {"STEERING": 4}
    assert gw.counts.decoded == len(frames) - 2
    line = summary(gw.counts, Counts(), 1.0, [])
    assert "rejected counter=1,counter_repeated=1 " in line and "counter_jumps STEERING=4 " in line

    # The columnar decoder (replay over arrays) gives the same verdicts and counts.
    columnar = Gateway(config)
    (state,) = [s for s in columnar.decoder.states if s.name == "STEERING"]
    counts = columnar.counts
    data = np.array([list(f.data) + [0] * (8 - len(f.data)) for f in frames], dtype=np.uint8)
    got = receive_block(
        state, np.arange(len(frames)) * 0.01, np.array([len(f.data) for f in frames]), data
    )
    assert [FRAME_REASONS.get(int(r)) for r in got.reason] == MAX_DELTA_VERDICTS
    assert counts.rejected == gw.counts.rejected
    assert counts.counter_jumps == gw.counts.counter_jumps


REJECTED_BETWEEN = [
    (0, None, None, None),
    (1, "crc", Reject.CRC, Reject.CRC),
    (2, None, None, None),  # +2 over one rejected frame: it went on through it
    (3, "dlc", Reject.DLC, Reject.DLC),
    (3, None, None, None),  # +1: the rejected frame was not the sender's next
    (4, "crc", Reject.CRC, Reject.CRC),
    (5, "dlc", Reject.DLC, Reject.DLC),
    (6, None, None, None),  # +3 over two
    (7, "crc", Reject.CRC, Reject.CRC),
    (10, None, Reject.COUNTER, None),  # +4 over one: beyond 1 + 1; within 3 + 1, a jump
    (11, None, None, None),
    (12, "crc", Reject.CRC, Reject.CRC),
    (11, None, Reject.COUNTER_REPEATED, Reject.COUNTER_REPEATED),  # a repeat stays one
    (12, None, None, None),
]
"""STEERING frames (counter, fault, verdict with max_delta_counter 1, with 3): a frame
rejected for its CRC or length widens the next counter's window by one."""


def _judge_in_batches(state, frames, t, split: int) -> list[Reject | None]:
    """The block rules' verdicts on `frames` received at `t` (s), `split` frames a batch."""
    verdicts: list[Reject | None] = []
    for a in range(0, len(frames), split):
        part = frames[a : a + split]
        data = np.array([list(f.data) + [0] * (8 - len(f.data)) for f in part], dtype=np.uint8)
        got = receive_block(state, t[a : a + split], np.array([len(f.data) for f in part]), data)
        verdicts += [FRAME_REASONS.get(int(r)) for r in got.reason]
    return verdicts


@pytest.mark.parametrize("max_delta", [1, 3])
def test_frames_rejected_for_crc_or_length_widen_the_next_counters_window(
    tmp_path, max_delta
) -> None:
    messages = {"STEERING": {"max_delta_counter": max_delta}}
    config = config_from_dict({"messages": messages}, "test", base_dir=tmp_path)
    frames = _steering_frames(config, [row[0] for row in REJECTED_BETWEEN])
    for frame, (_counter, fault, _strict, _tolerant) in zip(frames, REJECTED_BETWEEN, strict=True):
        if fault == "crc":
            frame.data[0] ^= 0x5A
        elif fault == "dlc":
            frame.data, frame.dlc = frame.data[:5], 5
    expected = [row[2] if max_delta == 1 else row[3] for row in REJECTED_BETWEEN]
    gw = Gateway(config)
    verdicts = []
    for k, frame in enumerate(frames):
        before = dict(gw.counts.rejected)
        gw.on_frame(frame, k * 0.01)
        new = {r for r, n in gw.counts.rejected.items() if n != before.get(r, 0)}
        verdicts.append(new.pop() if new else None)
    assert verdicts == expected
    # Only the +4 over one rejected frame lost frames: a jump where it is accepted.
    assert gw.counts.counter_jumps == ({} if max_delta == 1 else {"STEERING": 1})
    # The columnar decoder, whatever the batches, and cantools' decode (no Unpacker).
    t = np.arange(len(frames)) * 0.01
    for split in (len(frames), 5, 1):
        columnar = Gateway(config)
        (state,) = [s for s in columnar.decoder.states if s.name == "STEERING"]
        assert _judge_in_batches(state, frames, t, split) == expected, split
        assert columnar.counts.rejected == gw.counts.rejected
        assert columnar.counts.counter_jumps == gw.counts.counter_jumps
    slow = Gateway(config)
    (state,) = [s for s in slow.decoder.states if s.name == "STEERING"]
    state.unpack = None
    for k, frame in enumerate(frames):
        slow.on_frame(frame, k * 0.01)
    assert slow.counts.rejected == gw.counts.rejected
    assert slow.counts.counter_jumps == gw.counts.counter_jumps


@pytest.mark.parametrize("value", [0, 16, -1])
def test_max_delta_counter_outside_1_to_modulo_minus_1_is_refused(tmp_path, value) -> None:
    with pytest.raises(
        ConfigError, match=r"max_delta_counter = -?\d+: must be an integer in \[1, 15\]"
    ):
        config_from_dict(
            {"messages": {"STEERING": {"max_delta_counter": value}}}, "test", base_dir=tmp_path
        )
