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


def test_ltr_is_the_static_moment_balance():
    m = RolloverMonitor(VEHICLE, EstimatorConfig())
    ay, phi = 5.0, math.radians(3.0)
    v = VEHICLE
    right_minus_left = v.mass * ay * v.cg_height + v.M_s * G * v.h_s * math.sin(phi)
    expected = right_minus_left / (v.track / 2) / (v.mass * G)
    assert m.ltr(ay, phi) == pytest.approx(expected, rel=1e-12)
    assert m.ltr(-ay, -phi) == pytest.approx(-expected, rel=1e-12)


def test_phi_lift_is_where_a_steady_turn_reaches_ltr_one():
    m = RolloverMonitor(VEHICLE, EstimatorConfig())
    c = VEHICLE.roll_coefficients()
    # Steady turn: phi = gain_m * a_y,m and a_y,m = a_y + g sin(phi) ~ a_y + g phi.
    phi = m.phi_lift
    ay = phi / (c.d_r1 / c.c_r2) - G * phi
    assert m.ltr(ay, phi) == pytest.approx(1.0, rel=1e-3)


def test_time_to_rollover_extrapolates_a_growing_roll_only():
    m = RolloverMonitor(VEHICLE, EstimatorConfig())
    phi, p = 0.5 * m.phi_lift, 0.1
    assert m.time_to_rollover(phi, p) == pytest.approx(0.5 * m.phi_lift / 0.1)
    assert m.time_to_rollover(phi, -p) == math.inf
    assert m.time_to_rollover(-phi, -p) == pytest.approx(0.5 * m.phi_lift / 0.1)
    assert m.time_to_rollover(1.1 * m.phi_lift, 0.0) == 0.0


def ay_for_ltr(m, target):
    # The a_y,m that gives the target LTR at zero roll (a pure rigid-body load transfer).
    return target / m._k_ay


def test_levels_rise_at_their_thresholds():
    config = EstimatorConfig()
    m = RolloverMonitor(VEHICLE, config)
    for target, level in (
        (0.5, WarningLevel.NONE),
        (0.65, WarningLevel.CAUTION),
        (0.85, WarningLevel.WARNING),
        (0.97, WarningLevel.CRITICAL),
    ):
        assert m.assess(ay_for_ltr(m, target), 0.0, 0.0, DT).level is level


def test_level_does_not_chatter_around_a_threshold():
    config = EstimatorConfig()
    m = RolloverMonitor(VEHICLE, config)
    levels = []
    for k in range(500):  # the index dithers +-0.03 around the caution threshold
        target = config.ltr_caution + (0.03 if k % 2 else -0.03)
        levels.append(m.assess(ay_for_ltr(m, target), 0.0, 0.0, DT).level)
    changes = sum(1 for a, b in itertools.pairwise(levels) if a != b)
    assert levels[-1] is WarningLevel.CAUTION
    assert changes == 1  # entered on the first high sample, then held


def test_level_falls_after_the_hold_time_once_below_the_band():
    config = EstimatorConfig(warning_hold=0.5)
    m = RolloverMonitor(VEHICLE, config)
    m.assess(ay_for_ltr(m, 0.9), 0.0, 0.0, DT)
    steps_to_drop = None
    for k in range(200):
        if m.assess(ay_for_ltr(m, 0.2), 0.0, 0.0, DT).level is WarningLevel.NONE:
            steps_to_drop = k + 1
            break
    assert steps_to_drop == pytest.approx(config.warning_hold / DT, abs=1)


def test_fast_growing_roll_raises_the_index_ahead_of_the_ltr():
    m = RolloverMonitor(VEHICLE, EstimatorConfig())
    phi = 0.4 * m.phi_lift
    calm = m.assess(0.0, phi, 0.0, DT)
    m.reset()
    rolling = m.assess(0.0, phi, 1.0, DT)
    assert rolling.index > calm.index
    assert rolling.time_to_rollover < 1.0
