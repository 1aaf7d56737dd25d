"""E5 (roll KF with sensor-bias states) and E6 (v_y anchored to E1), rollcan's own designs."""

import math
from dataclasses import replace

import numpy as np
import pytest

from rollcan.estimation import ALL_INPUTS, Estimator, EstimatorBank, EstimatorConfig, Input
from rollcan.estimation.lateral_velocity import AnchoredIntegrator
from rollcan.estimation.roll_1dof import OpenLoopRoll, RollRateKF
from rollcan.estimation.roll_bias_kf import RollBiasKF
from rollcan.estimation.signals import Inputs
from rollcan.vehicle import VehicleParams

DT = 0.01
COEFFS = VehicleParams().roll_coefficients()
GYRO_BIAS = math.radians(0.2)
ACCEL_BIAS = 0.05


def roll_truth(n, rng):
    """The 1-DOF model driven by a manoeuvre: straight 3 s, then smooth turns."""
    ay = np.zeros(n)
    t = np.arange(n) * DT
    turning = t > 3.0
    ay[turning] = 4.0 * np.sin(2 * np.pi * 0.2 * (t[turning] - 3.0))
    e4 = OpenLoopRoll(COEFFS)
    phi, p = np.zeros(n), np.zeros(n)
    for k in range(n):
        phi[k], p[k] = e4.x
        e4.step(ay[k], DT)
    return t, ay, phi, p, turning


@pytest.mark.parametrize("with_gyro", [True, False])
def test_e5_removes_sensor_biases_that_e2_and_e4_take_for_roll(with_gyro):
    rng = np.random.default_rng(2)
    n = 3000
    _t, ay, phi, p, turning = roll_truth(n, rng)
    config = EstimatorConfig()
    e2, e4, e5 = RollRateKF(COEFFS, config), OpenLoopRoll(COEFFS), RollBiasKF(COEFFS, config)
    err = {"E2": [], "E4": [], "E5": []}
    for k in range(n):
        ay_m = ay[k] + ACCEL_BIAS + rng.normal(0, config.sigma_ay)
        p_m = p[k] + GYRO_BIAS + rng.normal(0, config.sigma_roll_rate) if with_gyro else None
        straight = not turning[k]
        e2.step(ay_m, DT, p_m)
        e4.step(ay_m, DT)
        e5.step(ay_m, DT, p_m, straight)
        err["E2"].append(e2.state[0] - phi[k + 1] if k + 1 < n else 0.0)
        err["E4"].append(e4.x[0] - phi[k + 1] if k + 1 < n else 0.0)
        err["E5"].append(e5.state[0] - phi[k + 1] if k + 1 < n else 0.0)
    rms = {name: np.sqrt(np.mean(np.square(e[500:-1]))) for name, e in err.items()}
    assert e5.state[3] == pytest.approx(ACCEL_BIAS, abs=0.015)
    if with_gyro:
        assert e5.state[2] == pytest.approx(GYRO_BIAS, abs=math.radians(0.05))
        assert rms["E5"] < 0.5 * rms["E2"]
    assert rms["E5"] < 0.5 * rms["E4"], rms


def test_e6_follows_e1_when_linear_and_integrates_beyond():
    e6 = AnchoredIntegrator(tau_anchor=0.5, tau_free=10.0, linear_limit=4.0, release_hold=1.0)
    for _ in range(500):  # linear range: pulled onto E1's v_y whatever the kinematics say
        vy = e6.step(rate=0.1, ay_m=2.0, vy_linear=0.3, dt=DT)
    assert e6.anchored
    assert vy == pytest.approx(0.3 + 0.5 * 0.1, rel=1e-3)
    for _ in range(100):  # beyond the linear range: integrates the kinematics, 1 s
        vy_free = e6.step(rate=2.0, ay_m=8.0, vy_linear=-5.0, dt=DT)
    assert not e6.anchored
    expected = vy * math.exp(-1.0 / 10.0) + 10.0 * 2.0 * (1 - math.exp(-1.0 / 10.0))
    assert vy_free == pytest.approx(expected, rel=1e-6)
    e6.step(rate=0.0, ay_m=1.0, vy_linear=0.0, dt=DT)
    assert not e6.anchored  # still released: E1 recovers during release_hold


def test_rollcan_policy_makes_e5_and_e6_primary():
    bank = EstimatorBank(VehicleParams(), EstimatorConfig(primary="rollcan"))
    turn = Inputs(
        delta_f=0.02,
        wheel_fl=20.0,
        wheel_fr=20.0,
        wheel_rl=20.0,
        wheel_rr=20.0,
        yaw_rate=0.15,
        ay_m=3.0,
        roll_rate=0.0,
        valid=ALL_INPUTS,
    )
    s = bank.step(turn, DT)
    assert s.phi_source is Estimator.E5 and s.vy_source is Estimator.E6
    s = bank.step(replace(turn, valid=ALL_INPUTS & ~Input.ROLL_RATE), DT)
    assert s.phi_source is Estimator.E5  # E5 also runs without the roll-rate gyro
    assert s.phi == s.e5_phi and s.vy == s.e6_vy
