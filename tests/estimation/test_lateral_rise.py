"""The rise of a_y,m still to come while the driver steers fast into a turn, and the index
it leads to."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from rollcan.estimation.config import EstimatorConfig
from rollcan.estimation.lateral_rise import (
    AY_LIMIT,
    RISE_GAIN,
    STEER_RATE,
    LateralAccelRise,
)
from rollcan.estimation.roll_1dof import roll_matrices
from rollcan.estimation.rollover import RolloverMonitor, ramp_response
from rollcan.vehicle import G, VehicleParams

DT = 0.01
HORIZON = 0.1


def _ramps(steer_rate: float, ay_rate: float, steps: int = 30, sign: float = 1.0) -> float:
    """The rise after `steps` steps of a steering and an a_y,m ramping at these rates."""
    rise = LateralAccelRise(HORIZON)
    out = 0.0
    for k in range(steps):
        out = rise.step(sign * ay_rate * k * DT, sign * steer_rate * k * DT, DT)
    return out


def test_a_fast_steer_into_the_turn_predicts_the_rise_of_a_first_order_lag():
    # low-passed rates of exact ramps settle on the ramps' rates
    rise = _ramps(0.8, 50.0)
    assert rise == pytest.approx(RISE_GAIN * 50.0 * HORIZON, rel=1e-3)
    assert _ramps(0.8, 50.0, sign=-1.0) == pytest.approx(-rise, rel=1e-12)


@pytest.mark.parametrize(
    ("steer_rate", "ay_rate", "why"),
    [
        (0.5 * STEER_RATE, 20.0, "a slow steer (a lane change, a curve)"),
        (0.0, 20.0, "a held wheel"),
        (-0.8, 20.0, "steering out of the turn"),
        (0.8, -20.0, "a_y,m falling towards zero"),
    ],
)
def test_no_rise_unless_steering_fast_into_the_turn(steer_rate, ay_rate, why):
    # a_y,m offset so that it stays on one side of zero through the ramp
    rise = LateralAccelRise(HORIZON)
    out = 1.0
    for k in range(30):
        out = rise.step(5.0 + ay_rate * k * DT, 0.05 + steer_rate * k * DT, DT)
    assert out == 0.0, why


def test_a_missing_sample_restarts_the_rates():
    rise = LateralAccelRise(HORIZON)
    for k in range(30):
        rise.step(50.0 * k * DT, 0.8 * k * DT, DT)
    assert rise.step(None, 0.8 * 30 * DT, DT) == 0.0
    # no rate across the gap: a_y,m's starts again from zero with its next sample
    assert rise.step(50.0 * 32 * DT, 0.8 * 32 * DT, DT) == 0.0
    assert rise.step(50.0 * 33 * DT, 0.8 * 33 * DT, DT) > 0.0


def test_the_ramp_response_is_the_roll_model_driven_by_a_linear_input():
    coeffs = VehicleParams().roll_coefficients()
    A, B = roll_matrices(coeffs)
    h = 0.1
    r = ramp_response(A, B, h)
    sol = solve_ivp(
        lambda t, x: A @ x + B[:, 0] * (t / h), (0.0, h), [0.0, 0.0], rtol=1e-10, atol=1e-12
    )
    np.testing.assert_allclose(r, sol.y[:, -1], rtol=1e-6)


def test_a_rise_raises_the_index_ahead_and_the_tyres_bound_it():
    v = VehicleParams()
    m = RolloverMonitor(v, EstimatorConfig())
    ay, phi, p = 4.0, math.radians(2.0), math.radians(10.0)
    held = m.assess(ay, phi, p, DT).index
    m.reset()
    rising = m.assess(ay, phi, p, DT, rise=3.0).index
    assert rising > held
    # a rise beyond what the tyres give predicts what the tyres give
    assert m.rising_ltr(ay, phi, p, 50.0) == pytest.approx(
        m.rising_ltr(ay, phi, p, AY_LIMIT - (ay - G * math.sin(phi))), rel=1e-3
    )
