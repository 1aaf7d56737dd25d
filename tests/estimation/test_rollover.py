"""Rollover index, time to rollover and warning levels with hysteresis."""

import itertools
import math

import pytest

from rollcan.estimation.config import EstimatorConfig
from rollcan.estimation.rollover import RolloverMonitor
from rollcan.estimation.signals import WarningLevel
from rollcan.vehicle import G, VehicleParams

VEHICLE = VehicleParams()
DT = 0.01


def test_ltr_is_the_moment_balance_with_the_roll_inertia():
    m = RolloverMonitor(VEHICLE, EstimatorConfig())
    ay, phi, roll_accel = 5.0, math.radians(3.0), 2.0
    v = VEHICLE
    right_minus_left = (
        v.mass * ay * v.cg_height + v.M_s * G * v.h_s * math.sin(phi) - v.I_x * roll_accel
    )
    expected = right_minus_left / (v.track / 2) / (v.mass * G)
    assert m.ltr(ay, phi, roll_accel) == pytest.approx(expected, rel=1e-12)
    assert m.ltr(-ay, -phi, -roll_accel) == pytest.approx(-expected, rel=1e-12)


def test_phi_lift_is_where_a_steady_turn_reaches_ltr_one():
    m = RolloverMonitor(VEHICLE, EstimatorConfig())
    c = VEHICLE.roll_coefficients()
    # Steady turn: phi = gain_m * a_y,m and a_y,m = a_y + g sin(phi) ~ a_y + g phi.
    phi = m.phi_lift
    ay = phi / (c.d_r1 / c.c_r2) - G * phi
    assert m.ltr(ay, phi) == pytest.approx(1.0, rel=1e-3)


def _steady_ay_m(m: RolloverMonitor, phi: float) -> float:
    """The a_y,m that holds a steady roll `phi` in the roll model."""
    c = m.coefficients
    return phi * c.c_r2 / c.d_r1


def test_time_to_rollover_follows_the_roll_model_not_the_roll_rate():
    m = RolloverMonitor(VEHICLE, EstimatorConfig())

    # a_y,m that will hold the body past lift, the body still at half of it and rolling
    # out: the model predicts lift within the horizon
    def now(ay: float, phi: float, p: float) -> float:
        return m.ltr(ay - G * math.sin(phi), phi, m.roll_accel(ay, phi, p))

    ay_beyond = _steady_ay_m(m, 1.3 * m.phi_lift)
    half = 0.5 * m.phi_lift
    assert now(ay_beyond, half, 0.2) < 1.0
    ttr = m.time_to_rollover(ay_beyond, half, 0.2, now(ay_beyond, half, 0.2))
    assert 0.0 < ttr <= 0.5
    mirrored = m.time_to_rollover(-ay_beyond, -half, -0.2, now(-ay_beyond, -half, -0.2))
    assert mirrored == ttr
    # the same roll and roll rate with an a_y,m that holds only 60 % of lift: the
    # suspension stops the roll first, whatever a straight extrapolation of p says
    ay_short = _steady_ay_m(m, 0.6 * m.phi_lift)
    assert (m.phi_lift - half) / 0.2 < 1.0  # extrapolating p would reach lift in 1 s
    assert m.time_to_rollover(ay_short, half, 0.2, now(ay_short, half, 0.2)) == math.inf
    assert m.time_to_rollover(0.0, 1.1 * m.phi_lift, 0.0, 1.05) == 0.0


def steady_turn(m: RolloverMonitor, target: float) -> tuple[float, float]:
    """(a_y,m, phi) of a steady turn whose LTR is `target` (bisection on a_y,m)."""
    lo, hi = 0.0, 30.0
    for _ in range(60):
        ay = 0.5 * (lo + hi)
        phi = _steady_phi(m, ay)
        lo, hi = (ay, hi) if m.ltr(ay - G * math.sin(phi), phi) < target else (lo, ay)
    return ay, _steady_phi(m, ay)


def _steady_phi(m: RolloverMonitor, ay_m: float) -> float:
    c = m.coefficients
    return ay_m * c.d_r1 / c.c_r2


def test_levels_rise_at_their_thresholds():
    config = EstimatorConfig()
    m = RolloverMonitor(VEHICLE, config)
    for target, level in (
        (0.5, WarningLevel.NONE),
        (0.65, WarningLevel.CAUTION),
        (0.85, WarningLevel.WARNING),
        (0.97, WarningLevel.CRITICAL),
    ):
        assert m.assess(*steady_turn(m, target), 0.0, DT).level is level


def test_level_does_not_chatter_around_a_threshold():
    config = EstimatorConfig()
    m = RolloverMonitor(VEHICLE, config)
    levels = []
    for k in range(500):  # the index dithers +-0.03 around the caution threshold
        target = config.ltr_caution + (0.03 if k % 2 else -0.03)
        levels.append(m.assess(*steady_turn(m, target), 0.0, DT).level)
    changes = sum(1 for a, b in itertools.pairwise(levels) if a != b)
    assert levels[-1] is WarningLevel.CAUTION
    assert changes == 1  # entered on the first high sample, then held


def test_level_falls_after_the_hold_time_once_below_the_band():
    config = EstimatorConfig(warning_hold=0.5)
    m = RolloverMonitor(VEHICLE, config)
    m.assess(*steady_turn(m, 0.9), 0.0, DT)
    steps_to_drop = None
    for k in range(200):
        if m.assess(*steady_turn(m, 0.2), 0.0, DT).level is WarningLevel.NONE:
            steps_to_drop = k + 1
            break
    assert steps_to_drop == pytest.approx(config.warning_hold / DT, abs=1)


def test_roll_on_its_way_to_lift_raises_the_index_ahead_of_the_ltr():
    m = RolloverMonitor(VEHICLE, EstimatorConfig())
    ay = _steady_ay_m(m, 1.3 * m.phi_lift)
    phi = 0.5 * m.phi_lift
    settled = m.assess(_steady_ay_m(m, phi), phi, 0.0, DT)  # a steady turn at that roll
    m.reset()
    rolling = m.assess(ay, phi, 0.0, DT)  # the same roll, the body still rolling out
    assert rolling.index > settled.index
    assert abs(rolling.index) > abs(rolling.ltr)
    assert rolling.time_to_rollover < 1.0


def _balance(m: RolloverMonitor, ay_m: float, phi: float, p: float) -> float:
    """The moment balance's LTR at this state, unbounded."""
    return m.ltr(ay_m - G * math.sin(phi), phi, m.roll_accel(ay_m, phi, p))


def test_past_lift_the_ltr_and_index_stay_at_one_and_the_wheels_are_off_the_ground():
    m = RolloverMonitor(VEHICLE, EstimatorConfig())
    for target in (1.01, 1.2, 2.0, 2.9):  # a_y,m up to 30 m/s^2
        ay, phi = steady_turn(m, target)
        assert _balance(m, ay, phi, 0.0) >= target - 1e-9  # the balance is past lift
        for sign in (1.0, -1.0):
            risk = m.assess(sign * ay, sign * phi, 0.0, DT)
            assert (risk.ltr, risk.index) == (sign * 1.0, sign * 1.0), target
            assert risk.wheel_lift, target
            assert risk.time_to_rollover == 0.0
            assert risk.level is WarningLevel.CRITICAL
    # rolling out fast towards the outside, far past lift: still bounded
    ay, phi = steady_turn(m, 3.0)
    risk = m.assess(ay, 1.5 * phi, 2.0, DT)
    assert abs(risk.index) <= 1.0 and abs(risk.ltr) <= 1.0 and risk.wheel_lift


def test_below_lift_no_wheel_is_off_the_ground():
    m = RolloverMonitor(VEHICLE, EstimatorConfig())
    ay, phi = steady_turn(m, 0.97)
    risk = m.assess(ay, phi, 0.0, DT)
    assert risk.ltr == pytest.approx(0.97, abs=1e-6)
    assert not risk.wheel_lift and risk.time_to_rollover > 0.0


def test_a_lift_predicted_ahead_bounds_the_index_without_lifting_the_wheels_now():
    m = RolloverMonitor(VEHICLE, EstimatorConfig())
    # The body upright and a_y,m stepping up: the roll is still to come, so the balance
    # now is below 1 (the roll acceleration takes load transfer) while the one predicted
    # lookahead ahead is past it.
    found = None
    for k in range(1, 400):
        ay = 0.05 * k
        ahead = m.predicted_ltr(ay, 0.0, 0.0, m._ahead)
        if _balance(m, ay, 0.0, 0.0) < 1.0 < ahead:
            found = ay
            break
    assert found is not None
    m.reset()
    risk = m.assess(found, 0.0, 0.0, DT)
    assert risk.index == 1.0 and not risk.wheel_lift and risk.ltr < 1.0


def test_wheel_lift_clears_when_the_balance_drops_below_one_and_the_level_holds():
    m = RolloverMonitor(VEHICLE, EstimatorConfig())
    assert m.assess(*steady_turn(m, 1.5), 0.0, DT).wheel_lift
    after = m.assess(*steady_turn(m, 0.5), 0.0, DT)
    assert not after.wheel_lift and after.ltr == pytest.approx(0.5, abs=1e-6)
    assert after.level is WarningLevel.CRITICAL  # held for warning_hold


def test_a_critical_threshold_past_lift_is_refused():
    from rollcan.estimation.config import ConfigError

    EstimatorConfig(ltr_critical=1.0)
    with pytest.raises(
        ConfigError, match=r"ltr_critical = 1\.2: must be in \[0, 1\]: .* never reached"
    ):
        EstimatorConfig(ltr_critical=1.2)
