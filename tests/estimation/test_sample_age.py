"""Samples carried to the step's time by their age."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from rollcan.estimation import EstimatorBank
from rollcan.estimation.lateral_rise import LowPassRate
from rollcan.estimation.roll_1dof import roll_matrices
from rollcan.estimation.sample_age import ACCEL_FLOOR, MAX_AGE, carried_rate, usable_age
from rollcan.estimation.signals import Input, Inputs
from rollcan.vehicle import VehicleParams

DT = 0.01


@pytest.mark.parametrize(
    ("age", "used"),
    [
        (0.006, 0.006),
        (0.0, 0.0),
        (-0.003, 0.0),
        (math.nan, 0.0),
        (0.5, MAX_AGE),
        (math.inf, MAX_AGE),
    ],
)
def test_an_age_is_used_within_its_bounds(age, used):
    assert usable_age(age) == used


def test_a_rate_is_carried_by_its_acceleration_and_small_ones_hardly():
    big = 20.0 * ACCEL_FLOOR
    assert carried_rate(1.0, big, 0.005) == pytest.approx(1.0 + 0.005 * big, rel=0.01)
    assert carried_rate(1.0, -big, 0.005) == pytest.approx(1.0 - 0.005 * big, rel=0.01)
    assert abs(carried_rate(1.0, 0.1 * ACCEL_FLOOR, 0.005) - 1.0) < 0.01 * 0.005 * ACCEL_FLOOR
    assert carried_rate(1.0, math.nan, 0.005) == 1.0
    assert carried_rate(1.0, big, math.nan) == 1.0


def test_the_low_passed_rate_settles_on_a_ramps_slope_and_restarts_after_a_gap():
    rate = LowPassRate()
    for k in range(40):
        rate.step(3.0 * k * DT, DT)
    assert rate.rate == pytest.approx(3.0, rel=1e-4)
    assert rate.step(None, DT) == 0.0
    assert rate.step(5.0, DT) == 0.0  # no rate across the gap


def _roll_rate_error(ages: float, delay: float) -> float:
    """E5's roll-rate RMS error (rad/s) against the roll model's truth at the step times,
    fed a_y,m and p_m sampled `delay` s before each step and reported `ages` s old."""
    vehicle = VehicleParams()
    A, B = roll_matrices(vehicle.roll_coefficients())

    def ay_m(t):
        return 6.0 * math.sin(2 * math.pi * 2.0 * t)

    t_end = 6.0
    truth = solve_ivp(
        lambda t, x: A @ x + B[:, 0] * ay_m(t),
        (0.0, t_end),
        [0.0, 0.0],
        dense_output=True,
        rtol=1e-9,
        atol=1e-12,
        max_step=0.002,
    ).sol
    bank = EstimatorBank(vehicle)
    errors = []
    for k in range(1, int(t_end / DT)):
        t = k * DT
        taken = max(t - delay, 0.0)
        inputs = Inputs(
            ay_m=ay_m(taken),
            roll_rate=float(truth(taken)[1]),
            ay_m_age=ages,
            roll_rate_age=ages,
            valid=Input.LAT_ACCEL | Input.ROLL_RATE,
        )
        out = bank.step(inputs, DT)
        if t > 2.0:
            errors.append(out.p - float(truth(t)[1]))
    return float(np.sqrt(np.mean(np.square(errors))))


def test_samples_carried_by_their_age_halve_the_lag_of_the_roll_rate():
    delay = 0.006  # the average age of an unsynchronised 100 Hz sample, and then some
    unaware = _roll_rate_error(0.0, delay)
    carried = _roll_rate_error(delay, delay)
    on_time = _roll_rate_error(0.0, 0.0)
    assert carried < 0.5 * unaware
    assert carried < on_time + 0.5 * (unaware - on_time)
