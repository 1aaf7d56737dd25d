"""What goes into the estimator bank and what comes out: plain numbers in SI units, ISO 8855.

A left turn has delta_f > 0, r > 0, a_y > 0 and phi > 0 (right side down).
"""

from __future__ import annotations

import math
import operator
from dataclasses import dataclass
from enum import IntEnum, IntFlag


class Input(IntFlag):
    """One bit per estimator input; a set bit in `Inputs.valid` means usable now.

    The bit order is also the order of the fault bits in the warning frame.
    """

    STEER = 1 << 0
    WHEEL_FL = 1 << 1
    WHEEL_FR = 1 << 2
    WHEEL_RL = 1 << 3
    WHEEL_RR = 1 << 4
    YAW_RATE = 1 << 5
    LAT_ACCEL = 1 << 6
    LONG_ACCEL = 1 << 7
    ROLL_RATE = 1 << 8


ALL_INPUTS = Input(sum(int(flag) for flag in Input))
NO_INPUTS = Input(0)

_INPUT_SETS: dict[int, Input] = {}


def input_set(bits: int) -> Input:
    """Input(bits), looked up: IntFlag's constructor costs more than a step's bit logic."""
    flags = _INPUT_SETS.get(bits)
    if flags is None:
        if len(_INPUT_SETS) >= 1 << len(Input):  # bits beyond Input's: keep it bounded
            _INPUT_SETS.clear()
        flags = _INPUT_SETS[bits] = Input(bits)
    return flags


@dataclass(slots=True)
class Inputs:
    """One snapshot of the sensor values. A value is used only if its bit is in `valid`
    and it is finite and within its plausible magnitude (_FIELDS).

    delta_f: road-wheel angle, rad, + left. wheel_*: wheel circumferential speeds, m/s,
    negative when reversing if the car reports direction. yaw_rate: r_m, rad/s.
    ay_m, ax_m: body-fixed accelerometer, m/s^2 (a_y,m = a_y cos(phi) + g sin(phi)).
    roll_rate: p_m, rad/s (many cars have no roll-rate sensor: leave its bit clear).
    *_age: how old the yaw rate's, a_y,m's and roll rate's samples are at this snapshot,
    s (the step's time less the frame's); the bank carries the roll rate to the step's
    time by its sample's age (rollcan.estimation.sample_age). 0: taken now, or not known.
    """

    delta_f: float = 0.0
    wheel_fl: float = 0.0
    wheel_fr: float = 0.0
    wheel_rl: float = 0.0
    wheel_rr: float = 0.0
    yaw_rate: float = 0.0
    ay_m: float = 0.0
    ax_m: float = 0.0
    roll_rate: float = 0.0
    yaw_rate_age: float = 0.0
    ay_m_age: float = 0.0
    roll_rate_age: float = 0.0
    valid: Input = NO_INPUTS

    def usable_set(self) -> Input:
        """The inputs marked valid whose values are finite and physically plausible."""
        return Input(self.usable_bits())

    def usable_bits(self) -> int:
        """`usable_set` as a plain int (IntFlag's operators are slow on the per-step path)."""
        valid = int(self.valid)
        usable = 0
        for bit, value, limit in zip(_CHECK_BITS, _check_values(self), _CHECK_LIMITS, strict=True):
            # abs() <= limit is False for NaN and for +-inf.
            if valid & bit and abs(value) <= limit:
                usable |= bit
        return usable


_FIELDS: dict[Input, tuple[str, float]] = {
    # input: (field, largest plausible magnitude in SI units); beyond it a value is a fault
    Input.STEER: ("delta_f", 1.0),  # rad road-wheel angle (57 deg)
    Input.WHEEL_FL: ("wheel_fl", 150.0),  # m/s
    Input.WHEEL_FR: ("wheel_fr", 150.0),
    Input.WHEEL_RL: ("wheel_rl", 150.0),
    Input.WHEEL_RR: ("wheel_rr", 150.0),
    Input.YAW_RATE: ("yaw_rate", 5.0),  # rad/s
    Input.LAT_ACCEL: ("ay_m", 50.0),  # m/s^2
    Input.LONG_ACCEL: ("ax_m", 50.0),  # m/s^2
    Input.ROLL_RATE: ("roll_rate", 5.0),  # rad/s
}
_CHECK_BITS = tuple(int(flag) for flag in _FIELDS)
_CHECK_LIMITS = tuple(limit for _name, limit in _FIELDS.values())
_check_values = operator.attrgetter(*(name for name, _limit in _FIELDS.values()))
INPUT_OF_FIELD: dict[str, Input] = {name: flag for flag, (name, _limit) in _FIELDS.items()}
"""Inputs field name -> its validity bit."""
PLAUSIBLE_LIMIT: dict[str, float] = {name: limit for name, limit in _FIELDS.values()}
"""Inputs field name -> its largest plausible magnitude, SI units (beyond it: a fault)."""
AGE_FIELD: dict[str, str] = {name: f"{name}_age" for name in ("yaw_rate", "ay_m", "roll_rate")}
"""Inputs field name -> the field of its sample's age, for the inputs that have one."""


class Estimator(IntEnum):
    """Which estimator a primary value comes from (also the warning frame's VAL_ table)."""

    NONE = 0
    E1 = 1  # 3-DOF KF, r_m and p_m
    E2 = 2  # 1-DOF KF, p_m
    E3 = 3  # 3-DOF KF, r_m only
    E4 = 4  # 1-DOF open loop, eq. (6)
    VY_NEW = 5  # lateral velocity by eq. (8)-(10)
    VY_OLD = 6  # lateral velocity by eq. (7)
    E5 = 7  # rollcan: 1-DOF KF with sensor-bias states
    E6 = 8  # rollcan: eq. (10) integrated, anchored to E3 in the linear range
    KINEMATIC = 9  # rollcan: v_y of tyres that do not slip (b r), below min_speed


class WarningLevel(IntEnum):
    """Rollover warning levels, as in the warning frame's VAL_ table."""

    NONE = 0
    CAUTION = 1
    WARNING = 2
    CRITICAL = 3


@dataclass(slots=True)
class States:
    """Every estimator's output for one step, plus one primary value per state.

    Angles rad, rates rad/s, velocities m/s. Prefixes name the estimator (docs/paper.md).
    """

    e1_vy: float = 0.0
    e1_r: float = 0.0
    e1_phi: float = 0.0
    e1_p: float = 0.0
    e2_phi: float = 0.0
    e2_p: float = 0.0
    e3_vy: float = 0.0
    e3_r: float = 0.0
    e3_phi: float = 0.0
    e3_p: float = 0.0
    e4_phi: float = 0.0
    e4_p: float = 0.0
    vy_old: float = 0.0
    vy_new: float = 0.0
    e5_phi: float = 0.0
    e5_p: float = 0.0
    e5_gyro_bias: float = 0.0
    e5_accel_bias: float = 0.0
    e6_vy: float = 0.0
    vx: float = 0.0
    phi: float = 0.0
    p: float = 0.0
    vy: float = 0.0
    phi_source: Estimator = Estimator.NONE
    vy_source: Estimator = Estimator.NONE
    phi_valid: bool = False
    p_valid: bool = False
    vy_valid: bool = False
    vx_valid: bool = False
    ltr: float = 0.0
    """The load-transfer ratio, + left turn, |ltr| <= 1 (rollcan.estimation.rollover)."""
    time_to_rollover: float = math.inf
    rollover_index: float = 0.0
    """The signed rollover index, |rollover_index| <= 1."""
    warning_level: WarningLevel = WarningLevel.NONE
    wheel_lift: bool = False
    """The estimated load transfer has reached +-1: the inner wheels are estimated off the
    ground (ltr and rollover_index are +-1 and time_to_rollover 0 then)."""
    used: Input = NO_INPUTS
    """The inputs that were usable and used this step."""
    frozen: Input = NO_INPUTS
    """Inputs marked valid whose value has stopped moving while the car moves (stuck
    sensors): not used, and reported as faults (rollcan.estimation.frozen)."""
    low_speed: bool = False
    """True while v_x is below the 3-DOF model's minimum speed (E1/E3 held)."""
    roll_adapted: bool = False
    """The 1-DOF roll model in use is (in part) the adapted one, not the vehicle file's."""
    adaptation_fault: bool = False
    """A sensor fault (stuck, noisy, inconsistent) keeps the adaptation from learning."""
    restarted: bool = False
    """True on a step that restarted every estimator (its dt was longer than max_dt)."""
    bank: float = 0.0
    """rad, the road's bank (+ right side down, the sign of roll; road_tilt.RoadBank)."""
    grade: float = 0.0
    """rad, the road's grade (+ uphill)."""
    phi_abs: float = 0.0
    """rad, the body's roll relative to gravity: phi (relative to the road) + bank."""
    bank_valid: bool = False
    """The bank estimate is current (moving, in the linear range, steering steady); held
    otherwise."""
    bank_confounded: bool = False
    """The bank cannot be told apart from the body's roll now (a curve near the end of the
    linear range: a roll-gain error would read as bank)."""
    grade_valid: bool = False
