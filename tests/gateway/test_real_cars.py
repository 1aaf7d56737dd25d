"""The example cars of examples/cars/ against opendbc: its CANPacker writes a drive in each
car's DBC with the car maker's counters and checksums, rollcan decodes it.

A slalom at 15 m/s is packed frame by frame (each message at its own period) from the SI
truth through the inverse of the example's own mapping; replayed through rollcan's step it
gives no rejection, and every decoded input equals the truth within the signal's
resolution. The same frames with one checksum, one counter and one length corrupted give
exactly those rejections (the Toyota maps no message with a counter: two), and nothing
else: the next frame of a message whose frame was rejected for its checksum or length
steps its counter by two over it, which is no counter fault and no frame lost.
"""

from __future__ import annotations

import math
from pathlib import Path

import can
import pytest
from cantools.database.can import Database
from opendbc.can.packer import CANPacker

from rollcan.gateway.config import checksum_field, load_config, load_database
from rollcan.gateway.counts import Reject
from rollcan.gateway.schema import GatewayConfig
from rollcan.gateway.step import Gateway, run_frames
from rollcan.resources import checkout_root

CARS = checkout_root() / "examples" / "cars"
EXAMPLES = ["vw_mqb", "toyota_tss2", "hyundai_canfd", "honda_civic"]
UNMAPPED = {"honda_civic": {"yaw_rate", "roll_rate"}}
"""What a car's DBC has no signal for (the rest: the roll rate only)."""
DURATION = 6.0  # s


def truth(t: float) -> dict[str, float]:
    """SI inputs of a slalom at 15 m/s, + left (ISO 8855)."""
    v, wheelbase = 15.0, 2.7
    delta = 0.03 * math.sin(2 * math.pi * 0.4 * t)
    yaw = v * delta / wheelbase
    return {
        "delta_f": delta,
        "yaw_rate": yaw,
        "ay_m": v * yaw,
        "ax_m": 0.5 * math.cos(2 * math.pi * 0.2 * t),
        **{f"wheel_{c}": v * (1 + 0.01 * k) for k, c in enumerate(("fl", "fr", "rl", "rr"))},
    }


def physical(config: GatewayConfig, t: float) -> dict[str, dict[str, float]]:
    """The DBC values of every mapped message at time t: the inverse of the mapping."""
    values: dict[str, dict[str, float]] = {}
    for m in config.inputs:
        value = (truth(t)[m.name] - m.offset) / m.scale
        signals = values.setdefault(m.message, {})
        if m.sign_signal is not None:
            signals[m.sign_signal] = float(value < 0)
            value = abs(value)
        signals[m.signal] = value
    return values


def drive(config: GatewayConfig, db: Database) -> list[can.Message]:
    """The frames opendbc's CANPacker writes for the drive, in time order."""
    packer = CANPacker(str(config.dbc))
    periods = {m.message: m.period for m in config.inputs}
    frames = []
    for name, period in periods.items():
        message = db.get_message_by_name(name)
        for k in range(int(DURATION / period)):
            t = k * period
            _, data, _ = packer.make_can_msg(name, 0, physical(config, t)[name])
            frames.append(
                can.Message(
                    timestamp=t,
                    arbitration_id=message.frame_id,
                    is_extended_id=bool(message.is_extended_frame),
                    is_fd=len(data) > 8,
                    bitrate_switch=len(data) > 8,
                    data=data,
                )
            )
    frames.sort(key=lambda f: f.timestamp)
    return frames


def resolution(db: Database, config: GatewayConfig, name: str) -> float:
    """One LSB of input `name`, SI."""
    m = next(m for m in config.inputs if m.name == name)
    return abs(db.get_message_by_name(m.message).get_signal_by_name(m.signal).scale * m.scale)


@pytest.fixture(params=EXAMPLES)
def car(request) -> tuple[GatewayConfig, Database, list[can.Message]]:
    config = load_config(CARS / request.param / "rollcan.toml")
    db = load_database(config.dbc)
    return config, db, drive(config, db)


def test_a_drive_packed_by_opendbc_decodes_to_the_truth_with_no_rejection(car) -> None:
    config, db, frames = car
    gw = Gateway(config)
    for frame in frames:
        for name, value, valid in gw.decoder.decode(frame, frame.timestamp):
            assert valid
            assert abs(value - truth(frame.timestamp)[name]) <= resolution(db, config, name)
    counts = gw.counts
    assert counts.decoded == counts.received == len(frames)
    assert not counts.rejected and not counts.signal_rejected and counts.ignored == 0
    unmapped = UNMAPPED.get(config.source.split("/")[-2], {"roll_rate"})
    assert len({m.name for m in config.inputs}) == 9 - len(unmapped)

    replay = Gateway(config)
    results = list(run_frames(replay, frames))
    assert len(results) >= DURATION * config.rate_hz - 1
    assert not replay.counts.rejected and not replay.counts.signal_rejected
    assert all(not r.faults for r in results[10:])  # nothing stale, nothing rejected


def test_one_checksum_one_counter_one_length_corrupted_are_exactly_those_rejections(
    car,
) -> None:
    config, db, frames = car
    protected = next(m for m in config.inputs if m.crc_signal is not None)
    counted = next((m for m in config.inputs if m.counter_signal is not None), None)
    by_id = {db.get_message_by_name(m.message).frame_id: m.message for m in config.inputs}
    corrupted = list(frames)

    def index_of(message: str, last: bool = False) -> int:
        hits = [i for i, f in enumerate(frames) if by_id[f.arbitration_id] == message]
        return hits[-1] if last else hits[len(hits) // 2]

    i = index_of(protected.message)
    field = checksum_field(db.get_message_by_name(protected.message), protected.crc_signal)
    data = corrupted[i].data
    corrupted[i] = _with_data(corrupted[i], field.write(data, field.read(data) ^ 1))
    expected = {Reject.CRC: 1, Reject.DLC: 1}
    if counted is not None:
        # The message's last frame, its counter moved on to jump by max_delta_counter + 1
        # from the frame before, its checksum made right by opendbc (a later frame would
        # jump back).
        j = index_of(counted.message, last=True)
        message = db.get_message_by_name(counted.message)
        counter = message.decode(bytes(frames[j].data))[counted.counter_signal]
        values = physical(config, frames[j].timestamp)[counted.message]
        modulo = 1 << message.get_signal_by_name(counted.counter_signal).length
        assert counted.max_delta_counter + 1 < modulo
        values[counted.counter_signal] = (counter + counted.max_delta_counter) % modulo
        _, data, _ = CANPacker(str(config.dbc)).make_can_msg(counted.message, 0, values)
        corrupted[j] = _with_data(frames[j], data)
        expected[Reject.COUNTER] = 1
    other = next(m for m in reversed(config.inputs) if m.message != protected.message)
    k = index_of(other.message)
    corrupted[k] = _with_data(corrupted[k], bytes(corrupted[k].data)[:-1])
    gw = Gateway(config)
    list(run_frames(gw, corrupted))
    assert gw.counts.rejected == expected
    # A frame rejected for its checksum or length was received: the next one's counter,
    # 2 past the last good one's, steps over it. No frame was lost: no counter jump.
    assert not gw.counts.counter_jumps
    assert gw.counts.decoded == len(frames) - sum(expected.values())
    assert not gw.counts.signal_rejected


def _with_data(frame: can.Message, data: bytes | bytearray) -> can.Message:
    return can.Message(
        timestamp=frame.timestamp,
        arbitration_id=frame.arbitration_id,
        is_extended_id=frame.is_extended_id,
        is_fd=frame.is_fd,
        bitrate_switch=frame.bitrate_switch,
        data=bytes(data),
    )


def test_every_example_car_is_tested() -> None:
    assert sorted(p.name for p in CARS.iterdir() if p.is_dir()) == sorted(EXAMPLES)
    assert (CARS / "LICENSE.opendbc").read_text().count("Comma.ai") == 1
    assert all(Path(CARS / car / "rollcan.toml").is_file() for car in EXAMPLES)
