"""States -> rollcan's output frames (ROLLCAN_STATE, ROLLCAN_WARNING of dbc/rollcan.dbc).

Each frame carries an alive counter (+1 per frame, modulo 16) and a CRC-8 SAE J1850 in
byte 0 over the other bytes and the data ID (frame ID & 0xFF). Angles go out in degrees.
A value outside its DBC range is clipped and counted; a NaN/inf goes out as 0 with its
valid bit clear and is counted.
"""

from __future__ import annotations

import math

import can
from cantools.database.can import Database, Message

from rollcan.estimation.signals import Input, States
from rollcan.gateway import e2e
from rollcan.gateway.config import OutputConfig, crc_byte_index
from rollcan.gateway.counts import Counts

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

# Plain-int bits for the per-step loop: an IntFlag `&` costs about 1 us, nine of them a step.
_FAULT_BITS = tuple((int(flag), name) for flag, name in FAULT_SIGNALS.items())

_CRC = e2e.crc_function("crc8_sae_j1850")
_DEG = 180.0 / math.pi


class _Output:
    """One output message: its counter and CRC byte."""

    def __init__(self, message: Message) -> None:
        self.message = message
        self.crc_signal = f"{message.name}_CRC"
        self.counter_signal = f"{message.name}_COUNTER"
        self.crc_byte = crc_byte_index(message, self.crc_signal)
        self.counter_modulo = 1 << message.get_signal_by_name(self.counter_signal).length
        self.counter = 0
        self.limits = {s.name: (s.minimum, s.maximum) for s in message.signals}


class OutputEncoder:
    """Encodes one step's States into the state and warning frames."""

    strict = False
    """cantools' strict range check on encode: redundant after the clipping in `_frame`
    (tests/perf/test_output_encoder.py runs both and compares the bytes)."""

    def __init__(self, db: Database, output: OutputConfig, counts: Counts) -> None:
        self.counts = counts
        self.state = _Output(db.get_message_by_name(output.state_message))
        self.warning = _Output(db.get_message_by_name(output.warning_message))

    def encode(
        self, states: States, faults: Input, bus_fault: bool, now: float
    ) -> list[can.Message]:
        """The frames for one step, stamped `now` (s). `faults`: inputs stale or rejected."""
        state_valid = {
            "RollAngleValid": states.phi_valid,
            "RollRateValid": states.p_valid,
            "LatVelocityValid": states.vy_valid,
            "LongVelocityValid": states.vx_valid,
        }
        state_values = {
            "RollAngle": (states.phi * _DEG, "RollAngleValid"),
            "RollRate": (states.p * _DEG, "RollRateValid"),
            "LatVelocity": (states.vy, "LatVelocityValid"),
            "LongVelocity": (states.vx, "LongVelocityValid"),
        }
        signals: dict[str, float] = {}
        for name, (value, valid_name) in state_values.items():
            if not math.isfinite(value):
                self.counts.not_finite_out[name] += 1
                value, state_valid[valid_name] = 0.0, False
            signals[name] = value
        signals.update({k: int(v) for k, v in state_valid.items()})
        frames = [self._frame(self.state, signals, now)]

        ttr = states.time_to_rollover
        _, ttr_max = self.warning.limits["TimeToRollover"]
        # The DBC's maximum means "not predicted" (or later than it): saturating to it is
        # the encoding, not a clip worth counting. inf is the estimator's "not predicted".
        ttr = min(ttr, ttr_max)
        index = states.rollover_index
        warning: dict[str, float] = {
            "WarningLevel": int(states.warning_level),
            "PrimaryRollSource": int(states.phi_source),
            "PrimaryLatVelSource": int(states.vy_source),
            "LowSpeedHold": int(states.low_speed),
            "FaultBus": int(bus_fault),
        }
        for name, value in (("RolloverIndex", index), ("TimeToRollover", ttr)):
            if not math.isfinite(value):
                self.counts.not_finite_out[name] += 1
                value = 0.0
            warning[name] = value
        fault_bits = int(faults)
        for bit, name in _FAULT_BITS:
            warning[name] = 1 if fault_bits & bit else 0
        frames.append(self._frame(self.warning, warning, now))
        return frames

    def _frame(self, out: _Output, signals: dict[str, float], now: float) -> can.Message:
        for name, value in signals.items():
            lo, hi = out.limits[name]
            if (lo is not None and value < lo) or (hi is not None and value > hi):
                self.counts.clipped[name] += 1
                signals[name] = lo if lo is not None and value < lo else hi
        signals[out.counter_signal] = out.counter
        signals[out.crc_signal] = 0
        out.counter = (out.counter + 1) % out.counter_modulo
        # Every signal is set and within its DBC range (clipped above), which is all that
        # strict=True re-checks, at two thirds of encode's cost.
        payload = out.message.encode(signals, scaling=True, padding=False, strict=self.strict)
        data = e2e.apply_crc(payload, out.crc_byte, _CRC, out.message.frame_id & 0xFF)
        return can.Message(
            timestamp=now,
            arbitration_id=out.message.frame_id,
            is_extended_id=bool(out.message.is_extended_frame),
            data=data,
        )
