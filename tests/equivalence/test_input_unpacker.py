"""The decoder's Unpacker gives cantools' decoded values (functional, not timed)."""

from __future__ import annotations

import random

import cantools
import pytest

from rollcan.gateway.config import default_config, load_database, project_dbc_path
from rollcan.gateway.counts import Counts
from rollcan.gateway.input_decoder import InputDecoder, Unpacker

MIXED_DBC = """VERSION ""

BS_:

BU_: ECU

BO_ 291 MIXED: 8 ECU
 SG_ IntelSigned : 3|11@1- (0.25,-10) [-266|245.75] "" ECU
 SG_ IntelUnsigned : 14|9@1+ (1,0) [0|511] "" ECU
 SG_ MotoSigned : 31|12@0- (0.01,0.5) [-20|21] "" ECU
 SG_ MotoUnsigned : 35|7@0+ (2,100) [100|354] "" ECU
 SG_ MotoWide : 44|16@0- (1,0) [-32768|32767] "" ECU
 SG_ Named : 60|3@0+ (1,0) [0|7] "" ECU

BO_ 2147484000 EXTENDED: 6 ECU
 SG_ Wide : 0|33@1- (0.5,3) [0|0] "" ECU
 SG_ OneBit : 47|1@0+ (1,0) [0|1] "" ECU

VAL_ 291 Named 0 "off" 1 "on" 7 "error";
"""


def _compare(message, rng: random.Random, n: int = 3000) -> None:
    names = [s.name for s in message.signals]
    assert Unpacker.problem(message, names) is None
    unpack = Unpacker(message, names)
    payloads = [bytes(rng.randrange(256) for _ in range(message.length)) for _ in range(n)]
    payloads += [b"\x00" * message.length, b"\xff" * message.length]
    payloads += [bytes([0x80] * message.length), bytes([0x7F] * message.length)]
    for data in payloads:
        ours = unpack(data)
        theirs = message.decode(data, decode_choices=False, scaling=True)
        assert ours.keys() == theirs.keys()
        for name, value in theirs.items():
            assert float(ours[name]) == float(value), (message.name, name, data.hex())


def test_project_input_messages_decode_as_cantools_does():
    db = cantools.database.load_file(project_dbc_path())
    rng = random.Random(7)
    for name in ("STEERING", "WHEEL_SPEEDS", "IMU_YAW_ACCEL", "IMU_ROLL"):
        _compare(db.get_message_by_name(name), rng)


def test_motorola_signed_offset_and_wide_signals_decode_as_cantools_does():
    db = cantools.database.load_string(MIXED_DBC, strict=True)
    rng = random.Random(8)
    for message in db.messages:
        _compare(message, rng)


def test_a_wrong_unpacker_is_caught():
    """The comparison above can fail: a one-bit shift in one field must be seen."""
    db = cantools.database.load_string(MIXED_DBC, strict=True)
    message = db.get_message_by_name("MIXED")
    unpack = Unpacker(message, [s.name for s in message.signals])
    name, big, shift, *rest = unpack.fields[2]
    unpack.fields = (*unpack.fields[:2], (name, big, shift + 1, *rest), *unpack.fields[3:])
    data = bytes(range(1, 9))
    assert unpack(data)[name] != message.decode(data, decode_choices=False)[name]


def test_the_decoder_uses_it_for_the_project_messages_and_cantools_otherwise():
    config = default_config()
    decoder = InputDecoder(load_database(config.dbc), config.inputs, Counts())
    assert all(dec.unpack is not None for dec in decoder.states)
    float_dbc = MIXED_DBC.replace(
        "VAL_ 291",
        'BO_ 300 FLOATY: 8 ECU\n SG_ Value : 0|32@1- (1,0) [0|0] "" ECU\n\n'
        "SIG_VALTYPE_ 300 Value : 1;\nVAL_ 291",
    )
    message = cantools.database.load_string(float_dbc).get_message_by_name("FLOATY")
    assert message.signals[0].is_float
    assert "float" in Unpacker.problem(message, ["Value"])


@pytest.mark.parametrize("payload", [b"\x00" * 8, bytes(range(8))])
def test_decoded_inputs_do_not_depend_on_the_path(payload):
    """Through InputDecoder, the unpacker's values and cantools' give the same inputs."""
    config = default_config()
    db = load_database(config.dbc)
    fast = InputDecoder(db, config.inputs, Counts())
    slow = InputDecoder(db, config.inputs, Counts())
    for dec in slow.states:
        dec.unpack = None
    import can

    rng = random.Random(3)
    for k in range(2000):
        for dec in fast.states:
            data = bytes(rng.randrange(256) for _ in range(dec.message.length))
            msg = can.Message(
                arbitration_id=dec.message.frame_id,
                is_extended_id=bool(dec.message.is_extended_frame),
                data=data,
            )
            assert fast.decode(msg, k * 0.01) == slow.decode(msg, k * 0.01)
    assert fast.counts.rejected == slow.counts.rejected
    assert payload  # both payload cases run the same comparison on fresh decoders


def test_signal_values_is_the_codec_the_decoder_uses():
    config = default_config()
    db = load_database(config.dbc)
    decoder = InputDecoder(db, config.inputs, Counts())
    rng = random.Random(4)
    for dec in decoder.states:
        data = bytes(rng.randrange(256) for _ in range(dec.message.length))
        extended = bool(dec.message.is_extended_frame)
        values = decoder.signal_values(dec.message.frame_id, extended, data)
        theirs = dec.message.decode(data, decode_choices=False)
        assert values and all(float(v) == float(theirs[k]) for k, v in values.items())
        assert {m.signal for m in dec.mappings} <= values.keys()
