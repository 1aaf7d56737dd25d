"""States -> rollcan's output frames (ROLLCAN_STATE, ROLLCAN_WARNING, ROLLCAN_ROAD of
dbc/rollcan.dbc).

ROLLCAN_ROAD (the road's bank and grade, the roll relative to gravity) goes out when the
output DBC has a message of that name (`ROAD_MESSAGE`): an output DBC with only the state
and warning messages (a maker's layout) gets those two frames a step.

Each frame carries an alive counter (+1 per frame, modulo its length) and a checksum, by
default a CRC-8 SAE J1850 in byte 0 over the other bytes and the data ID (frame ID &
0xFF); [output] may name any algorithm of rollcan.gateway.checksums, its data ID and the
two signals (a maker's layout, as opendbc's CANParser checks it). Angles go out in degrees.
A value outside its DBC range is clipped and counted; a NaN/inf goes out as 0 with its
valid bit clear and is counted.

`encode` runs every step, and cantools' Message.encode does a lot of Python work a frame
(a dict of raws, a conversion call per signal, two bitstruct packs; docs/performance.md).
`_PackedOutput` reads each signal's layout from the cantools Message once (scale, offset,
range, bit position, length, signedness, byte order) and ORs the raw integers of a step
into one int that becomes the payload: the same bytes (tests/equivalence/test_output_encoder.py
compares them with cantools' for thousands of States, on the project DBC and on a
Motorola-order one). A message it does not cover (container, multiplexed, float signals,
overlapping signals, a signal the encoder does not fill, a value range whose raws could
overflow the field) goes through cantools' encode (`_CantoolsOutput`).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from typing import Any

import can
from cantools.database.can import Database, Message, Signal

from rollcan.estimation.signals import Input, States
from rollcan.gateway.checksums import bind
from rollcan.gateway.config import ConfigError, OutputConfig, checksum_field
from rollcan.gateway.counts import Counts
from rollcan.gateway.layout import lsb_shift
from rollcan.gateway.message_state import is_fd_message
from rollcan.gateway.signal_range import clip, clip_to_signal, dbc_range

FAULT_SIGNALS: dict[Input, str] = {
    Input.STEER: "FaultSteer",
    Input.WHEEL_FL: "FaultWheelFL",
    Input.WHEEL_FR: "FaultWheelFR",
    Input.WHEEL_RL: "FaultWheelRL",
    Input.WHEEL_RR: "FaultWheelRR",
    Input.YAW_RATE: "FaultYawRate",
    Input.LAT_ACCEL: "FaultLatAccel",
    Input.LONG_ACCEL: "FaultLongAccel",
    Input.ROLL_RATE: "FaultRollRate",
}
"""Fault bit of each input in the warning frame."""

# Plain-int bits for the per-step loop: IntFlag operators are slow (nine `&` a step).
_FAULT_BITS = tuple((int(flag), name) for flag, name in FAULT_SIGNALS.items())
ROLL_ADAPTED = 1 << 16
ADAPTATION_FAULT = 1 << 17
WHEEL_LIFT = 1 << 18
STATE_FLAGS = (
    (ROLL_ADAPTED, "RollModelAdapted"),
    (ADAPTATION_FAULT, "AdaptationFault"),
    (WHEEL_LIFT, "WheelLift"),
)
"""One-bit signals of the warning frame from the estimator's state, beside the fault bits
(sent where the output DBC's warning message has them)."""

STATE_VALUES = ("RollAngle", "RollRate", "LatVelocity", "LongVelocity")
STATE_INTS = ("RollAngleValid", "RollRateValid", "LatVelocityValid", "LongVelocityValid")
WARNING_VALUES = ("RolloverIndex", "TimeToRollover")
WARNING_INTS = (
    "WarningLevel",
    "PrimaryRollSource",
    "PrimaryLatVelSource",
    "LowSpeedHold",
    "FaultBus",
)
"""The signals `encode` fills besides counter, CRC and fault bits, in its order: physical
values (floats), then integers (valid bits, enumerations)."""
ROAD_MESSAGE = "ROLLCAN_ROAD"
"""The road-tilt message, sent where the output DBC has it (its name is not configurable)."""
ROAD_VALUES = ("RoadBank", "RoadGrade", "RollAngleAbs")
ROAD_INTS = ("RoadBankValid", "RoadGradeValid", "RollAngleAbsValid", "RoadBankConfounded")
"""The road frame's signals, as STATE_VALUES and STATE_INTS: the first len(ROAD_VALUES) of
ROAD_INTS are the valid bits of ROAD_VALUES, in their order (cleared for a NaN/inf)."""

_DEG = 180.0 / math.pi
_Field = tuple[str, float, float, float, float, int, int, bool]
"""A packed signal: name, DBC minimum and maximum, offset, scale, raw mask, shift in the
payload int, big-endian."""
_TABLE_MAX = 1 << 13
"""At most this many combinations of a message's integer signals are tabulated."""


class _Output:
    """One output message: its counter, checksum, and the signals `encode` fills.

    `frame(values, ints, flags, now)`: `values` (floats) in the order of `value_names`,
    `ints` in the order of `int_names`, `flags` the int whose bits (`flag_bits`: (bit,
    signal name)) set the one-bit signals to 1.
    """

    def __init__(
        self,
        message: Message,
        value_names: Sequence[str],
        int_names: Sequence[str],
        flag_bits: Sequence[tuple[int, str]],
        counts: Counts,
        output: OutputConfig,
    ) -> None:
        self.message = message
        self.value_names = tuple(value_names)
        self.int_names = tuple(int_names)
        self.flag_bits = tuple(flag_bits)
        self.counts = counts
        self.output = output
        self.crc_signal, self.counter_signal = output.signal_names(message.name)
        self.counter_modulo = 1 << message.get_signal_by_name(self.counter_signal).length
        self.counter = 0
        self.frame_id = message.frame_id
        self.protect(message.frame_id)
        self.is_extended_id = bool(message.is_extended_frame)
        self.is_fd = is_fd_message(message)  # FD (with bit-rate switch) when the DBC says so
        self.limits = {s.name: (s.minimum, s.maximum) for s in message.signals}

    def protect(self, frame_id: int) -> None:
        """Bind the checksum to the frame ID the frames go out with (the data ID is the
        DBC ID's, as the decoder binds it)."""
        out = self.output
        self.protection = bind(
            out.crc_algorithm,
            frame_id,
            checksum_field(self.message, self.crc_signal),
            out.data_id_of(self.message.frame_id),
        )
        self.crc_byte = self.protection.byte
        self.crc_compute = self.protection.compute

    def frame(
        self, values: tuple[float, ...], ints: tuple[int, ...], flags: int, now: float
    ) -> can.Message:
        raise NotImplementedError

    def _message(self, payload: bytes, counter: int, now: float) -> can.Message:
        """The frame of `payload` (checksum field 0) with its checksum for alive counter
        value `counter` set, stamped `now`."""
        if self.crc_byte is not None:
            data = bytearray(payload)
            data[self.crc_byte] = self.crc_compute(data, counter)
        else:
            data = self.protection.apply(payload, counter)
        return can.Message(
            timestamp=now,
            arbitration_id=self.frame_id,
            is_extended_id=self.is_extended_id,
            is_fd=self.is_fd,
            bitrate_switch=self.is_fd,
            data=data,
        )


class _CantoolsOutput(_Output):
    """Encodes with cantools' Message.encode: the fallback, and the tests' reference."""

    def __init__(self, *args: Any, strict: bool = False) -> None:
        super().__init__(*args)
        self.strict = strict

    def frame(
        self, values: tuple[float, ...], ints: tuple[int, ...], flags: int, now: float
    ) -> can.Message:
        signals: dict[str, float] = dict(zip(self.value_names, values, strict=True))
        signals.update(zip(self.int_names, ints, strict=True))
        for bit, name in self.flag_bits:
            signals[name] = 1 if flags & bit else 0
        clipped = self.counts.clipped
        for name, value in signals.items():
            held = clip(value, *self.limits[name])
            if held != value:
                clipped[name] += 1
                signals[name] = held
        counter = self.counter
        signals[self.counter_signal] = counter
        signals[self.crc_signal] = 0
        self.counter = (counter + 1) % self.counter_modulo
        # Every signal is set and within its DBC range (clipped above), which is all that
        # strict=True re-checks, at two thirds of encode's cost.
        payload = self.message.encode(signals, scaling=True, padding=False, strict=self.strict)
        return self._message(payload, counter, now)


def _reverse(bits: int, length: int) -> int:
    """A big-endian-int bit pattern as bits of the little-endian int (bytes reversed)."""
    return int.from_bytes(bits.to_bytes(length, "big"), "little")


def _bits(signal: Signal, raw: int, length: int) -> int:
    """`raw` (two's complement if negative) at its place in the little-endian payload int."""
    bits = (raw & ((1 << signal.length) - 1)) << lsb_shift(signal, length)
    return _reverse(bits, length) if signal.byte_order == "big_endian" else bits


def _raw(signal: Signal, value: float) -> int:
    """cantools' scaled -> raw conversion of a numeric value (an int for integer signals,
    which are all `_PackedOutput` packs: `packing_problem`)."""
    return int(signal.conversion.numeric_scaled_to_raw(value))


def packing_problem(
    message: Message,
    names: Sequence[str],
    flag_names: Sequence[str] = (),
    output: OutputConfig | None = None,
) -> str | None:
    """Why `_PackedOutput` cannot encode `message` (None: it can).

    `names`: the signals filled with values clipped to their DBC range; `flag_names`: the
    signals filled with 0 or 1. With the CRC and counter they must be exactly the
    message's signals, and no value they (or the counter, or the CRC's placeholder 0) can
    take may overflow its field (cantools' bitstruct would raise an OverflowError; the
    packer would wrap it).
    """
    if message.is_container:
        return "container message"
    if message.is_multiplexed():
        return "multiplexed"
    crc, counter = (output or OutputConfig()).signal_names(message.name)
    expected = [*names, *flag_names, crc, counter]
    actual = [s.name for s in message.signals]
    if sorted(actual) != sorted(expected):
        return f"signals differ from the encoder's: {sorted(set(actual) ^ set(expected))}"
    n = message.length
    used = 0
    for s in message.signals:
        if s.conversion.is_float:
            return f"{s.name}: float signal"
        shift = lsb_shift(s, n)
        if s.length < 1 or shift < 0 or shift + s.length > 8 * n:
            return f"{s.name}: not inside the payload"
        field = _bits(s, -1, n)
        if used & field:
            return f"{s.name}: overlaps another signal"
        used |= field
        if s.name in flag_names:
            values = [clip_to_signal(s, 0), clip_to_signal(s, 1)]
        elif s.name in names:
            # A clipped value lies in [minimum, maximum] and scaled -> raw is monotonic,
            # so the raws of the two limits bound every raw.
            if s.minimum is None or s.maximum is None:
                return f"{s.name}: no DBC range to clip to"
            values = [s.minimum, s.maximum]
        elif s.name == counter:
            if s.length > 12:
                return f"{s.name}: counter longer than 12 bits (looked up per value)"
            values = [0, (1 << s.length) - 1]
        else:
            values = [0]  # the CRC, until it is set
        if any(abs(v) >= 2**53 for v in values):
            # Beyond it an int value's true division (in `_PackedOutput.frame`) and
            # LinearIntegerConversion's integer path could round differently.
            return f"{s.name}: range beyond float precision"
        raws = [_raw(s, v) for v in values]
        if s.is_signed:
            lo, hi = -(1 << (s.length - 1)), (1 << (s.length - 1)) - 1
        else:
            lo, hi = 0, (1 << s.length) - 1
        if not all(lo <= raw <= hi for raw in raws):
            return f"{s.name}: raws {raws} overflow its {s.length} bits"
    return None


class _PackedOutput(_Output):
    """Packs the payload from the signals' layouts: cantools' bytes, no cantools call.

    Float values go through cantools' scaled -> raw, round((value - offset) / scale):
    LinearConversion's own operations; IdentityConversion's round(value) and
    LinearIntegerConversion's exact-quotient path give the same integer within 2**53
    (`packing_problem`). Negative raws go in two's complement (raw & mask), as bitstruct
    packs them. The integer signals are looked up together: every combination of values
    in their DBC ranges is packed at start by cantools' own conversion (at most
    `_TABLE_MAX` of them; a combination not in the table takes the float path, clipping
    and all). So are the flag signals (every combination, with the names it clips) and
    the counter.
    """

    def __init__(self, *args: Any) -> None:
        super().__init__(*args)
        message = self.message
        n = self.length = message.length
        by_name = {s.name: s for s in message.signals}
        self.fields = tuple(self._field(by_name[name]) for name in self.value_names)
        int_signals = [by_name[name] for name in self.int_names]
        self.int_fields = tuple(self._field(s) for s in int_signals)
        self.has_big = any(s.byte_order == "big_endian" for s in message.signals)
        # The int values -> their bits, for every combination within the DBC ranges.
        self.int_table: dict[tuple[int, ...], int] = {}
        ranges = [
            range(math.ceil(lo), math.floor(hi) + 1) for lo, hi in map(dbc_range, int_signals)
        ]
        if math.prod(len(r) for r in ranges) <= _TABLE_MAX:
            per_value = [
                {v: _bits(s, _raw(s, v), n) for v in r}
                for s, r in zip(int_signals, ranges, strict=True)
            ]
            for combo in itertools.product(*ranges):
                bits = 0
                for value, table in zip(combo, per_value, strict=True):
                    bits |= table[value]
                self.int_table[combo] = bits
        counter = by_name[self.counter_signal]
        self.counter_bits = tuple(
            _bits(counter, _raw(counter, k), n) for k in range(self.counter_modulo)
        )
        self.flag_mask = 0
        for bit, _ in self.flag_bits:
            self.flag_mask |= bit
        # flags & flag_mask -> (bits of the flag signals, names they clip).
        self.flag_table: dict[int, tuple[int, tuple[str, ...]]] = {}
        flag_signals = [(bit, by_name[name]) for bit, name in self.flag_bits]
        for pattern in range(1 << len(flag_signals)):
            flags, bits, clipped = 0, 0, []
            for k, (bit, s) in enumerate(flag_signals):
                value = (pattern >> k) & 1
                flags |= bit if value else 0
                held = clip_to_signal(s, value)
                if held != value:
                    clipped.append(s.name)
                bits |= _bits(s, _raw(s, held), n)
            self.flag_table[flags] = (bits, tuple(clipped))

    def _field(self, s: Signal) -> _Field:
        lo, hi = dbc_range(s)
        return (
            s.name,
            lo,
            hi,
            s.conversion.offset,
            s.conversion.scale,
            (1 << s.length) - 1,
            lsb_shift(s, self.length),
            s.byte_order == "big_endian",
        )

    def frame(
        self, values: tuple[float, ...], ints: tuple[int, ...], flags: int, now: float
    ) -> can.Message:
        clipped = self.counts.clipped
        table_bits = self.int_table.get(ints)
        big = 0
        if table_bits is None:  # an integer outside the table: packed and clipped one by one
            bits, big = self._pack(ints, self.int_fields, 0, 0)
        else:
            bits = table_bits
        bits, big = self._pack(values, self.fields, bits, big)
        flag_bits, flags_clipped = self.flag_table[flags & self.flag_mask]
        if flags_clipped:
            for name in flags_clipped:
                clipped[name] += 1
        counter = self.counter
        bits |= flag_bits | self.counter_bits[counter]
        self.counter = (counter + 1) % self.counter_modulo
        n = self.length
        if self.has_big:
            bits |= _reverse(big, n)
        return self._message(bits.to_bytes(n, "little"), counter, now)

    def _pack(
        self, values: Sequence[float], fields: tuple[_Field, ...], bits: int, big: int
    ) -> tuple[int, int]:
        """`values` clipped, counted and converted, ORed into (little bits, big bits)."""
        clipped = self.counts.clipped
        for value, (name, lo, hi, offset, scale, mask, shift, is_big) in zip(
            values, fields, strict=True
        ):
            held = clip(value, lo, hi)
            if held != value:
                clipped[name] += 1
            if is_big:
                big |= (round((held - offset) / scale) & mask) << shift
            else:
                bits |= (round((held - offset) / scale) & mask) << shift
        return bits, big


def j1939_id(
    frame_id: int, pgn: int | None, source_address: int | None, priority: int | None
) -> int:
    """A 29-bit J1939 ID: `frame_id`'s priority, PGN and source address, each replaced
    where given (priority << 26 | PGN << 8 | source address)."""
    if priority is not None:
        frame_id = (frame_id & ~(0x7 << 26)) | (priority << 26)
    if pgn is not None:
        frame_id = (frame_id & ~(0x3FFFF << 8)) | (pgn << 8)
    if source_address is not None:
        frame_id = (frame_id & ~0xFF) | source_address
    return frame_id & 0x1FFFFFFF


class OutputEncoder:
    """Encodes one step's States into the state and warning frames, and the road frame
    where the output DBC has `ROAD_MESSAGE` (`road` is None where it has not)."""

    strict = False
    """cantools' strict range check on encode (cantools path only): redundant after the
    clipping (tests/equivalence/test_output_encoder.py runs both and compares the bytes)."""

    packed = True
    """Pack payloads with `_PackedOutput` where it covers the message; False, or strict:
    cantools' Message.encode for every frame (the reference of tests and scripts/bench)."""

    def __init__(self, db: Database, output: OutputConfig, counts: Counts) -> None:
        self.counts = counts
        self.config = output
        state = db.get_message_by_name(output.state_message)
        warning = db.get_message_by_name(output.warning_message)
        self.state = self._output(state, STATE_VALUES, STATE_INTS, ())
        names = {s.name for s in warning.signals}
        flags = (*_FAULT_BITS, *((bit, n) for bit, n in STATE_FLAGS if n in names))
        self.warning = self._output(warning, WARNING_VALUES, WARNING_INTS, flags)
        self.road = self._road(db, output)
        if output.j1939:
            # The road frame has no PGN key: it keeps the PGN of its DBC ID if that is a
            # 29-bit one, and is not sent if not (an 11-bit ID's bits would make PGN 0,
            # J1939's TSC1), nor on the ID of another output (it would be read as that one).
            outs = [(self.state, output.state_pgn), (self.warning, output.warning_pgn)]
            road = self.road
            if road is not None and road.is_extended_id:
                outs.append((road, None))
            for out, pgn in outs:
                out.frame_id = j1939_id(out.frame_id, pgn, output.source_address, output.priority)
                out.is_extended_id = True
                out.protect(out.frame_id)
            others = (self.state.frame_id, self.warning.frame_id)
            if road is not None and (not road.is_extended_id or road.frame_id in others):
                self.road = None
        ttr_max = self.warning.limits["TimeToRollover"][1]
        self._ttr_max = ttr_max if ttr_max is not None else math.inf

    def _road(self, db: Database, output: OutputConfig) -> _Output | None:
        """The road frame's output, None if the DBC has no `ROAD_MESSAGE`; ConfigError if
        it lacks a signal the encoder fills."""
        try:
            road = db.get_message_by_name(ROAD_MESSAGE)
        except KeyError:
            return None
        needed = {*ROAD_VALUES, *ROAD_INTS, *output.signal_names(ROAD_MESSAGE)}
        missing = sorted(needed - {s.name for s in road.signals})
        if missing:
            raise ConfigError(f"{output.dbc}: {ROAD_MESSAGE} lacks signals {missing}")
        return self._output(road, ROAD_VALUES, ROAD_INTS, ())

    def _output(
        self,
        message: Message,
        value_names: Sequence[str],
        int_names: Sequence[str],
        flag_bits: Sequence[tuple[int, str]],
    ) -> _Output:
        args = (message, value_names, int_names, flag_bits, self.counts, self.config)
        flag_names = [name for _, name in flag_bits]
        names = [*value_names, *int_names]
        if (
            self.packed
            and not self.strict
            and packing_problem(message, names, flag_names, self.config) is None
        ):
            return _PackedOutput(*args)
        return _CantoolsOutput(*args, strict=self.strict)

    def encode(
        self, states: States, faults: Input, bus_fault: bool, now: float
    ) -> list[can.Message]:
        """The frames for one step, stamped `now` (s). `faults`: inputs stale or rejected."""
        isfinite = math.isfinite
        values: tuple[float, ...] = (states.phi * _DEG, states.p * _DEG, states.vy, states.vx)
        valid: tuple[int, ...] = (
            int(states.phi_valid),
            int(states.p_valid),
            int(states.vy_valid),
            int(states.vx_valid),
        )
        if not all(map(isfinite, values)):  # rare: sent as 0 with the valid bit clear
            not_finite = self.counts.not_finite_out
            for name in itertools.compress(STATE_VALUES, [not isfinite(v) for v in values]):
                not_finite[name] += 1
            valid = tuple(ok if isfinite(v) else 0 for v, ok in zip(values, valid, strict=True))
            values = tuple(v if isfinite(v) else 0.0 for v in values)
        state = self.state.frame(values, valid, 0, now)

        # The DBC's maximum means "not predicted" (or later than it): saturating to it is
        # the encoding, not a clip worth counting. inf is the estimator's "not predicted".
        ttr = min(states.time_to_rollover, self._ttr_max)
        index = states.rollover_index
        if not isfinite(index):
            self.counts.not_finite_out["RolloverIndex"] += 1
            index = 0.0
        if not isfinite(ttr):
            self.counts.not_finite_out["TimeToRollover"] += 1
            ttr = 0.0
        ints = (
            int(states.warning_level),
            int(states.phi_source),
            int(states.vy_source),
            int(states.low_speed),
            int(bus_fault),
        )
        flags = int(faults)
        if states.roll_adapted:
            flags |= ROLL_ADAPTED
        if states.adaptation_fault:
            flags |= ADAPTATION_FAULT
        if states.wheel_lift:
            flags |= WHEEL_LIFT
        warning = self.warning.frame((index, ttr), ints, flags, now)
        if self.road is None:
            return [state, warning]
        values = (states.bank * _DEG, states.grade * _DEG, states.phi_abs * _DEG)
        valid = (
            int(states.bank_valid),
            int(states.grade_valid),
            int(states.phi_valid),  # RollAngleAbs = RollAngle + RoadBank
            int(states.bank_confounded),
        )
        if not all(map(isfinite, values)):  # as the state frame's: 0, its valid bit clear
            not_finite = self.counts.not_finite_out
            finite = [isfinite(v) for v in values]
            for name in itertools.compress(ROAD_VALUES, [not ok for ok in finite]):
                not_finite[name] += 1
            valid = (
                *(bit if ok else 0 for bit, ok in zip(valid, finite, strict=False)),
                *valid[len(values) :],
            )
            values = tuple(v if ok else 0.0 for v, ok in zip(values, finite, strict=True))
        return [state, warning, self.road.frame(values, valid, 0, now)]
