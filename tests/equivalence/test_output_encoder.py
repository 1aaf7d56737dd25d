"""The output encoder's packer writes cantools' bytes and counts what cantools' path counts.

`OutputEncoder` packs payloads itself (`_PackedOutput`); with `packed = False` (or strict)
every frame goes through cantools' `Message.encode`, which is the reference here:
random States, every DBC boundary and its neighbours, NaN/inf, every fault pattern, every
warning level and source value (and ones outside the ranges), on the project DBC and on a
Motorola/mixed-order one with offsets and integer scales. The road frame (ROLLCAN_ROAD) is
also decoded with cantools and compared with the States it came from.
"""

from __future__ import annotations

import math
import random

import cantools
import pytest
from crccheck.crc import Crc8SaeJ1850

from rollcan.estimation.signals import ALL_INPUTS, Estimator, Input, States, WarningLevel
from rollcan.gateway import output_encoder as encoder_module
from rollcan.gateway.config import ConfigError, OutputConfig, load_config, load_database
from rollcan.gateway.counts import Counts
from rollcan.gateway.output_encoder import OutputEncoder, packing_problem


class StrictEncoder(OutputEncoder):
    strict = True


class CantoolsEncoder(OutputEncoder):
    packed = False


EXTREMES = [0.0, -0.0, 1e-9, -1e9, 1e9, math.inf, -math.inf, math.nan]

# (States attribute, output signal, factor from the States unit to the signal's)
FLOATS = [
    ("phi", "RollAngle", 180.0 / math.pi),
    ("p", "RollRate", 180.0 / math.pi),
    ("vy", "LatVelocity", 1.0),
    ("vx", "LongVelocity", 1.0),
    ("rollover_index", "RolloverIndex", 1.0),
    ("time_to_rollover", "TimeToRollover", 1.0),
    ("bank", "RoadBank", 180.0 / math.pi),
    ("grade", "RoadGrade", 180.0 / math.pi),
    ("phi_abs", "RollAngleAbs", 180.0 / math.pi),
]
# (States attribute, road frame bit): RollAngleAbs is valid as RollAngle is.
ROAD_BITS = [
    ("bank_valid", "RoadBankValid"),
    ("grade_valid", "RoadGradeValid"),
    ("phi_valid", "RollAngleAbsValid"),
    ("bank_confounded", "RoadBankConfounded"),
]


def _states(rng: random.Random) -> States:
    def value(scale: float) -> float:
        return rng.choice(EXTREMES) if rng.random() < 0.1 else rng.uniform(-2, 2) * scale

    return States(
        phi=value(0.7),
        p=value(3.0),
        vy=value(10.0),
        vx=value(100.0),
        phi_valid=rng.random() < 0.8,
        p_valid=rng.random() < 0.8,
        vy_valid=rng.random() < 0.8,
        vx_valid=rng.random() < 0.8,
        time_to_rollover=rng.choice([math.inf, rng.uniform(0, 10), -1.0, math.nan]),
        rollover_index=value(2.0),
        warning_level=rng.choice(list(WarningLevel)),
        phi_source=rng.choice(list(Estimator)),
        vy_source=rng.choice(list(Estimator)),
        low_speed=rng.random() < 0.5,
        bank=value(0.4),
        grade=value(0.4),
        phi_abs=value(0.7),
        bank_valid=rng.random() < 0.8,
        grade_valid=rng.random() < 0.8,
        bank_confounded=rng.random() < 0.3,
        roll_adapted=rng.random() < 0.3,
        adaptation_fault=rng.random() < 0.1,
        wheel_lift=rng.random() < 0.2,
    )


def _edges(db: cantools.database.can.Database, name: str) -> list[float]:
    """Values of signal `name` at and around its limits and its rounding ties."""
    sig = next(s for m in db.messages for s in m.signals if s.name == name)
    lo, hi, step = float(sig.minimum), float(sig.maximum), float(sig.scale)
    out = [0.0, -0.0, step / 2, -step / 2, 1.5 * step, -1.5 * step, 2.5 * step, -2.5 * step]
    for limit in (lo, hi):
        out += [limit, math.nextafter(limit, -math.inf), math.nextafter(limit, math.inf)]
        out += [limit - step / 2, limit + step / 2, limit - step, limit + step]
        out += [limit - 0.49 * step, limit + 0.49 * step, limit - 0.51 * step]
    out += [lo * 10, hi * 10, -1e300, 1e300, math.inf, -math.inf, math.nan]
    return out


def _run(fast: OutputEncoder, ref: OutputEncoder, cases) -> int:
    """Encode every (states, faults, bus_fault) with both; assert the same frames."""
    n = 0
    for k, (states, faults, bus_fault) in enumerate(cases):
        a = fast.encode(states, faults, bus_fault, k * 0.01)
        b = ref.encode(states, faults, bus_fault, k * 0.01)
        got = [(m.arbitration_id, m.is_extended_id, bytes(m.data), m.timestamp) for m in a]
        want = [(m.arbitration_id, m.is_extended_id, bytes(m.data), m.timestamp) for m in b]
        assert got == want, f"case {k}: {states}, faults {int(faults)}, bus {bus_fault}"
        assert all(isinstance(m.data, bytearray) for m in a)
        n += 1
    assert fast.counts == ref.counts
    return n


def _cases(db, seed: int, random_count: int):
    """Random States, then each float signal through its edges, then the integer fields."""
    rng = random.Random(seed)

    def random_faults() -> Input:
        return Input(rng.randrange(int(ALL_INPUTS) + 1))

    for _ in range(random_count):
        yield _states(rng), random_faults(), rng.random() < 0.1
    for attr, name, factor in FLOATS:
        for value in _edges(db, name):
            for _ in range(2):
                states = _states(rng)
                setattr(states, attr, value / factor)
                yield states, random_faults(), rng.random() < 0.5
    for bits in range(int(ALL_INPUTS) + 1):  # every fault pattern, and the bus fault
        yield _states(rng), Input(bits), bool(bits & 1)
    # Every warning level and source, and integers outside the DBC ranges (clipped).
    for level in [*WarningLevel, -1, 4, 7]:
        for source in range(-2, 19):
            states = _states(rng)
            states.warning_level = level
            states.phi_source = source
            states.vy_source = 16 - source
            yield states, random_faults(), False
    # The valid bits and LowSpeedHold from bools, and from ints outside 0/1 (clipped).
    for flag in (False, True, 0, 1, 2, -1):
        states = _states(rng)
        states.phi_valid = states.vy_valid = states.low_speed = flag
        states.bank_valid = states.bank_confounded = flag
        states.p_valid = states.grade_valid = not flag
        yield states, random_faults(), True


def _encoders(db, output: OutputConfig, cls=CantoolsEncoder):
    fast = OutputEncoder(db, output, Counts())
    ref = cls(db, output, Counts())
    return fast, ref


def test_packer_covers_the_project_messages():
    config = load_config(None)
    db = load_database(config.output.dbc)
    fast, ref = _encoders(db, config.output)
    for out in (fast.state, fast.warning, fast.road):
        assert isinstance(out, encoder_module._PackedOutput)
    assert fast.warning.int_table and fast.state.int_table and fast.road.int_table
    strict = StrictEncoder(db, config.output, Counts())
    for out in (ref.state, ref.warning, ref.road, strict.state, strict.road):
        assert isinstance(out, encoder_module._CantoolsOutput)


def test_non_strict_encoding_gives_the_strict_bytes_and_counts():
    config = load_config(None)
    db = load_database(config.output.dbc)
    fast, strict = _encoders(db, config.output, StrictEncoder)
    assert fast.strict is False
    rng = random.Random(4)
    cases = [
        (_states(rng), Input(rng.randrange(int(ALL_INPUTS) + 1)), rng.random() < 0.1)
        for _ in range(3000)
    ]
    for states, _, _ in cases:  # strict=True rejects values outside the VAL_ ranges
        states.phi_source = min(states.phi_source, Estimator.E5)
    assert _run(fast, strict, cases) == 3000
    counts = fast.counts
    assert sum(counts.clipped.values()) > 0 and sum(counts.not_finite_out.values()) > 0


def test_packed_bytes_and_counts_equal_cantools_on_the_project_dbc():
    config = load_config(None)
    db = load_database(config.output.dbc)
    fast, ref = _encoders(db, config.output)
    n = _run(fast, ref, _cases(db, seed=7, random_count=4000))
    assert n > 5000
    clipped = fast.counts.clipped
    for name in ("RollAngle", "RollRate", "LatVelocity", "LongVelocity", "RolloverIndex"):
        assert clipped[name] > 0
    for name in ("TimeToRollover", "WarningLevel", "PrimaryRollSource", "RollAngleValid"):
        assert clipped[name] > 0
    for name in ("RoadBank", "RoadGrade", "RollAngleAbs", "RoadBankValid", "RoadBankConfounded"):
        assert clipped[name] > 0
    assert set(fast.counts.not_finite_out) == {name for _, name, _ in FLOATS}


# ROLLCAN_STATE, ROLLCAN_WARNING and ROLLCAN_ROAD of dbc/rollcan.dbc in Motorola (and
# mixed) byte order, with offsets, binary scales (exact rounding ties), an integer scale, an
# integer signal with an offset, a fault bit without a range and one whose range clips 0 to 1.
MOTOROLA_DBC = """VERSION ""

BU_: ROLLCAN VEHICLE

BO_ 928 ROLLCAN_STATE: 8 ROLLCAN
 SG_ ROLLCAN_STATE_CRC : 7|8@0+ (1,0) [0|255] "" VEHICLE
 SG_ ROLLCAN_STATE_COUNTER : 15|4@0+ (1,0) [0|15] "" VEHICLE
 SG_ RollAngleValid : 11|1@0+ (1,0) [0|1] "" VEHICLE
 SG_ RollRateValid : 10|1@0+ (1,0) [0|1] "" VEHICLE
 SG_ LatVelocityValid : 9|1@0+ (1,0) [0|1] "" VEHICLE
 SG_ LongVelocityValid : 8|1@0+ (1,0) [0|1] "" VEHICLE
 SG_ RollAngle : 23|13@0- (0.01,0) [-40.96|40.95] "deg" VEHICLE
 SG_ RollRate : 26|13@0- (2,0) [-8192|8190] "deg/s" VEHICLE
 SG_ LatVelocity : 45|11@0- (0.25,0.5) [-255.5|256.25] "m/s" VEHICLE
 SG_ LongVelocity : 50|11@0+ (0.1,-50) [-50|154.7] "m/s" VEHICLE

BO_ 2147484577 ROLLCAN_WARNING: 8 ROLLCAN
 SG_ ROLLCAN_WARNING_CRC : 7|8@0+ (1,0) [0|255] "" VEHICLE
 SG_ ROLLCAN_WARNING_COUNTER : 8|4@1+ (1,0) [0|15] "" VEHICLE
 SG_ WarningLevel : 15|2@0+ (1,-1) [-1|2] "" VEHICLE
 SG_ FaultBus : 12|1@1+ (1,0) [0|1] "" VEHICLE
 SG_ LowSpeedHold : 13|1@0+ (1,0) [0|1] "" VEHICLE
 SG_ RolloverIndex : 23|10@0- (0.005,0) [-2.56|2.555] "" VEHICLE
 SG_ TimeToRollover : 32|8@1+ (0.02,0) [0|5.1] "s" VEHICLE
 SG_ FaultSteer : 47|1@0+ (1,0) [0|1] "" VEHICLE
 SG_ FaultWheelFL : 46|1@0+ (1,0) [0|0] "" VEHICLE
 SG_ FaultWheelFR : 45|1@0+ (1,0) [1|1] "" VEHICLE
 SG_ FaultWheelRL : 44|1@0+ (1,0) [0|1] "" VEHICLE
 SG_ FaultWheelRR : 43|1@0+ (1,0) [0|1] "" VEHICLE
 SG_ FaultYawRate : 42|1@0+ (1,0) [0|1] "" VEHICLE
 SG_ FaultLatAccel : 41|1@0+ (1,0) [0|1] "" VEHICLE
 SG_ FaultLongAccel : 40|1@0+ (1,0) [0|1] "" VEHICLE
 SG_ FaultRollRate : 55|1@0+ (1,0) [0|1] "" VEHICLE
 SG_ PrimaryRollSource : 51|4@0+ (1,0) [0|15] "" VEHICLE
 SG_ PrimaryLatVelSource : 56|4@1+ (1,0) [0|15] "" VEHICLE

BO_ 930 ROLLCAN_ROAD: 8 ROLLCAN
 SG_ ROLLCAN_ROAD_CRC : 7|8@0+ (1,0) [0|255] "" VEHICLE
 SG_ ROLLCAN_ROAD_COUNTER : 11|4@0+ (1,0) [0|15] "" VEHICLE
 SG_ RoadBankValid : 15|1@0+ (1,0) [0|1] "" VEHICLE
 SG_ RoadGradeValid : 14|1@1+ (1,0) [0|1] "" VEHICLE
 SG_ RollAngleAbsValid : 13|1@0+ (1,0) [0|1] "" VEHICLE
 SG_ RoadBankConfounded : 12|1@0+ (1,0) [0|1] "" VEHICLE
 SG_ RoadBank : 23|13@0- (0.0078125,0) [-30|30] "deg" VEHICLE
 SG_ RoadGrade : 26|13@0- (0.01,0.5) [-29.5|30.5] "deg" VEHICLE
 SG_ RollAngleAbs : 48|13@1- (0.01,0) [-40.96|40.95] "deg" VEHICLE
"""


def test_packed_bytes_and_counts_equal_cantools_on_a_motorola_dbc():
    db = cantools.database.load_string(MOTOROLA_DBC, strict=True)
    warning = db.get_message_by_name("ROLLCAN_WARNING")
    assert warning.is_extended_frame
    orders = {s.byte_order for m in db.messages for s in m.signals}
    assert orders == {"big_endian", "little_endian"}
    output = OutputConfig()
    fast, ref = _encoders(db, output)
    assert isinstance(fast.state, encoder_module._PackedOutput)
    assert isinstance(fast.warning, encoder_module._PackedOutput)
    assert isinstance(fast.road, encoder_module._PackedOutput)
    assert fast.state.has_big and fast.warning.has_big and fast.road.has_big
    n = _run(fast, ref, _cases(db, seed=11, random_count=4000))
    assert n > 5000
    clipped = fast.counts.clipped
    # FaultWheelFR's range [1, 1] clips every clear bit; LongVelocity's offset range.
    assert clipped["FaultWheelFR"] > 0 and clipped["LongVelocity"] > 0
    assert clipped["WarningLevel"] > 0 and "FaultWheelFL" not in clipped
    assert clipped["RoadGrade"] > 0 and clipped["RoadBank"] > 0


def test_a_wrong_packer_is_caught():
    """The comparison fails if a field is one bit off or its rounding differs."""
    config = load_config(None)
    db = load_database(config.output.dbc)
    # RollAngle at its rounding ties (0.01 deg steps), then its shift and its offset changed.
    cases = [(States(phi=math.radians((k + 0.5) * 0.01)), Input(0), False) for k in range(-99, 99)]
    fast, ref = _encoders(db, config.output)
    _run(fast, ref, cases)
    for index, change in ((6, 1), (3, 1e-9)):
        fast, ref = _encoders(db, config.output)
        entry = list(fast.state.fields[0])
        assert entry[0] == "RollAngle"
        entry[index] += change
        fast.state.fields = (tuple(entry), *fast.state.fields[1:])
        with pytest.raises(AssertionError, match="case"):
            _run(fast, ref, cases)


@pytest.mark.parametrize(
    ("edits", "problem"),
    [
        (
            [
                (
                    "RollAngle : 16|13@1- (0.01,0) [-40.96|40.95]",
                    "RollAngle : 16|13@1- (0.01,0) [-41|41]",
                )
            ],
            "overflow",
        ),
        (
            [
                (
                    "RollAngle : 16|13@1- (0.01,0) [-40.96|40.95]",
                    "RollAngle : 16|13@1- (0.01,0) [0|0]",
                )
            ],
            "no DBC range",
        ),
        ([("RollRateValid : 13|1@1+", "Spare : 13|1@1+")], "signals differ"),
        (
            [
                ("RollAngleValid : 12|", "RollAngleValid M : 12|"),
                ("RollRateValid : 13|", "RollRateValid m1 : 13|"),
            ],
            "multiplexed",
        ),
    ],
)
def test_messages_the_packer_does_not_cover_go_through_cantools(edits, problem):
    text = load_config(None).output.dbc.read_text()
    for old, new in edits:
        assert old in text
        text = text.replace(old, new)
    db = cantools.database.load_string(text, strict=True)
    message = db.get_message_by_name("ROLLCAN_STATE")
    names = encoder_module.STATE_VALUES + encoder_module.STATE_INTS
    assert problem in (packing_problem(message, names) or "")
    output = OutputConfig()
    fast = OutputEncoder(db, output, Counts())
    assert isinstance(fast.state, encoder_module._CantoolsOutput)
    assert isinstance(fast.warning, encoder_module._PackedOutput)
    if problem in ("overflow", "no DBC range"):  # encodes as cantools does
        states = States(phi=math.radians(10.0), p=0.1, phi_valid=True)
        _run(fast, CantoolsEncoder(db, output, Counts()), [(states, Input(3), False)] * 20)


def test_float_signals_go_through_cantools():
    text = load_config(None).output.dbc.read_text()
    old = "TimeToRollover : 27|8@1+ (0.02,0) [0|5.1]"
    assert old in text
    text = text.replace(old, "TimeToRollover : 64|32@1- (1,0) [0|5.1]")
    text = text.replace("BO_ 929 ROLLCAN_WARNING: 8", "BO_ 929 ROLLCAN_WARNING: 12")
    text += "\nSIG_VALTYPE_ 929 TimeToRollover : 1;\n"
    db = cantools.database.load_string(text, strict=True)
    message = db.get_message_by_name("ROLLCAN_WARNING")
    names = [*encoder_module.WARNING_VALUES, *encoder_module.WARNING_INTS]
    flags = [*encoder_module.FAULT_SIGNALS.values(), *(n for _, n in encoder_module.STATE_FLAGS)]
    assert "float signal" in (packing_problem(message, names, flags) or "")
    fast = OutputEncoder(db, OutputConfig(), Counts())
    assert isinstance(fast.warning, encoder_module._CantoolsOutput)
    assert isinstance(fast.state, encoder_module._PackedOutput)
    states = States(time_to_rollover=1.25, rollover_index=0.5)
    _run(fast, CantoolsEncoder(db, OutputConfig(), Counts()), [(states, Input(5), True)] * 20)


def _road_frames(db, output: OutputConfig, cases):
    """(states, decoded ROLLCAN_ROAD) for every case, from the packing encoder's frames."""
    fast = OutputEncoder(db, output, Counts())
    road = db.get_message_by_name("ROLLCAN_ROAD")
    counters = []
    for k, (states, faults, bus_fault) in enumerate(cases):
        frames = fast.encode(states, faults, bus_fault, k * 0.01)
        assert [f.arbitration_id for f in frames] == [928, 929, road.frame_id]
        frame = frames[2]
        assert frame.data[0] == Crc8SaeJ1850.calc(bytes(frame.data[1:]) + bytes([0xA2]))
        decoded = db.decode_message(road.frame_id, frame.data, decode_choices=False)
        counters.append(decoded["ROLLCAN_ROAD_COUNTER"])
        yield states, decoded
    assert counters == [k % 16 for k in range(len(counters))]  # +1 per frame, mod 16


def test_road_frame_decodes_to_the_states_it_came_from():
    """cantools' decoding of the road frames gives the States' bank, grade and absolute
    roll in degrees within half a resolution step (the DBC range clips), the bits exactly."""
    config = load_config(None)
    db = load_database(config.output.dbc)
    by_name = {s.name: s for s in db.get_message_by_name("ROLLCAN_ROAD").signals}
    assert db.get_message_by_name("ROLLCAN_ROAD").cycle_time == 10  # as ROLLCAN_STATE's
    n = held = 0
    for states, decoded in _road_frames(db, config.output, _cases(db, seed=3, random_count=3000)):
        finite = {}
        for attr, name, factor in FLOATS[-3:]:
            value = getattr(states, attr) * factor
            sig = by_name[name]
            finite[name] = math.isfinite(value)
            want = min(max(value, sig.minimum), sig.maximum) if finite[name] else 0.0
            held += want != value
            assert decoded[name] == pytest.approx(want, abs=sig.scale / 2 + 1e-9), (name, states)
        for (attr, bit), name in zip(ROAD_BITS, [n for _, n, _ in FLOATS[-3:]], strict=False):
            ok = min(max(int(getattr(states, attr)), 0), 1) if finite[name] else 0
            assert decoded[bit] == ok, (bit, states)
        flag = min(max(int(states.bank_confounded), 0), 1)
        assert decoded["RoadBankConfounded"] == flag
        n += 1
    assert n > 3000 and held > 100


def test_road_frame_signs_and_scaling():
    """+ right side down for bank and roll, + uphill for grade; RollAngleAbs scaled as
    RollAngle (0.01 deg) and RoadBank to 0.01 deg."""
    config = load_config(None)
    db = load_database(config.output.dbc)
    states = States(
        phi=math.radians(1.5),
        bank=math.radians(-2.34),
        grade=math.radians(4.56),
        phi_abs=math.radians(1.5 - 2.34),
        phi_valid=True,
        bank_valid=True,
        grade_valid=True,
    )
    [(_, road)] = _road_frames(db, config.output, [(states, Input(0), False)])
    assert road["RoadBank"] == pytest.approx(-2.34) and road["RoadGrade"] == pytest.approx(4.56)
    assert road["RollAngleAbs"] == pytest.approx(-0.84)
    assert (road["RoadBankValid"], road["RoadGradeValid"], road["RollAngleAbsValid"]) == (1, 1, 1)
    assert road["RoadBankConfounded"] == 0
    state = db.get_message_by_name("ROLLCAN_STATE").get_signal_by_name("RollAngle")
    absolute = db.get_message_by_name("ROLLCAN_ROAD").get_signal_by_name("RollAngleAbs")
    for attr in ("start", "length", "is_signed", "scale", "offset", "minimum", "maximum", "unit"):
        if attr != "start":
            assert getattr(absolute, attr) == getattr(state, attr), attr
    bank = db.get_message_by_name("ROLLCAN_ROAD").get_signal_by_name("RoadBank")
    assert bank.scale <= 0.01 and bank.minimum <= -30 and bank.maximum >= 30 and bank.is_signed


def test_warning_frame_state_bits_decode_to_the_states_they_came_from():
    """WheelLift, RollModelAdapted and AdaptationFault, decoded by cantools, are the
    States' bits; WheelLift sits in bit 56, clear of every other warning signal."""
    config = load_config(None)
    db = load_database(config.output.dbc)
    warning = db.get_message_by_name("ROLLCAN_WARNING")
    lift = warning.get_signal_by_name("WheelLift")
    assert (lift.start, lift.length, lift.byte_order) == (56, 1, "little_endian")
    assert "off the ground" in (lift.comment or "")
    fast = OutputEncoder(db, config.output, Counts())
    assert isinstance(fast.warning, encoder_module._PackedOutput)
    rng = random.Random(11)
    seen = set()
    for k in range(2000):
        states = _states(rng)
        frame = fast.encode(states, Input(rng.randrange(int(ALL_INPUTS) + 1)), False, k * 0.01)[1]
        decoded = db.decode_message(warning.frame_id, frame.data, decode_choices=False)
        bits = (states.wheel_lift, states.roll_adapted, states.adaptation_fault)
        names = ("WheelLift", "RollModelAdapted", "AdaptationFault")
        assert tuple(bool(decoded[n]) for n in names) == bits, (k, states)
        seen.add(bits)
    assert len(seen) == 8  # every combination went out


def test_a_dbc_without_the_road_message_gets_two_frames():
    db = load_database(load_config(None).output.dbc)
    db.messages.remove(db.get_message_by_name("ROLLCAN_ROAD"))
    db.refresh()
    fast, ref = _encoders(db, OutputConfig())
    assert fast.road is None and ref.road is None
    rng = random.Random(5)
    cases = [(_states(rng), Input(rng.randrange(int(ALL_INPUTS) + 1)), False) for _ in range(500)]
    assert _run(fast, ref, cases) == 500
    assert len(fast.encode(States(), Input(0), False, 0.0)) == 2


def test_a_road_message_lacking_a_signal_is_a_config_error():
    text = load_config(None).output.dbc.read_text()
    old = "RoadBankConfounded : 15|1@1+"
    assert old in text
    db = cantools.database.load_string(text.replace(old, "Spare : 15|1@1+"), strict=True)
    with pytest.raises(ConfigError, match=r"ROLLCAN_ROAD lacks signals \['RoadBankConfounded'\]"):
        OutputEncoder(db, OutputConfig(), Counts())
