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
    assert rms["E5"] < 0.6 * rms["E4"], rms  # 0.50x seen for the data-sheet Vanagon


def test_e6_learns_the_kinematic_bias_from_e1_and_integrates_beyond_the_linear_range():
    config = EstimatorConfig()
    e6 = AnchoredIntegrator(config)
    rng = np.random.default_rng(4)
    bias = 0.1  # m/s^2: 0.3 deg/s of yaw-gyro bias at 19 m/s
    vy_true = 0.0
    for _ in range(1000):  # 10 s in the linear range, the car holding v_y = 0.2 m/s
        vy_true = 0.2
        e1 = vy_true + rng.normal(0, config.e6_sigma_anchor)
        e6.step(rate=0.0 + bias + rng.normal(0, 0.05), ay_m=2.0, vy_linear=e1, dt=DT)
    assert e6.anchored
    assert e6.bias == pytest.approx(bias, abs=0.02)
    assert e6.y == pytest.approx(vy_true, abs=0.03)
    for _ in range(200):  # 2 s of a spin-out beyond the linear range: E1 is wrong by 3 m/s
        vy_true += 2.0 * DT
        e6.step(rate=2.0 + bias, ay_m=8.0, vy_linear=vy_true - 3.0, dt=DT)
    assert not e6.anchored
    leak = 1.0 - math.exp(-2.0 / config.e6_tau_free)  # what the leak takes over 2 s, roughly
    assert abs(e6.y - vy_true) < leak * vy_true + 0.05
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


STRAIGHT = Inputs(wheel_fl=20.0, wheel_fr=20.0, wheel_rl=20.0, wheel_rr=20.0, valid=ALL_INPUTS)


def _drive(bank: EstimatorBank, inputs: Inputs, seconds: float) -> list:
    return [bank.step(inputs, DT) for _ in range(round(seconds / DT))]


@pytest.mark.parametrize(
    "fault",
    [
        pytest.param(math.radians(5.0), id="yaw-gyro-biased-5-deg-s"),
        pytest.param(0.2, id="yaw-gyro-stuck-after-a-turn"),
    ],
)
def test_e6_stays_bounded_and_honest_with_a_bad_yaw_gyro_driving_straight(fault):
    """Straight at 20 m/s, the yaw gyro reading `fault` rad/s for 270 s, then healthy.

    The true v_y is zero throughout. Without the straight-driving check E6 drifted to
    hundreds of m/s, flagged valid, and stayed tens of m/s off after the gyro recovered.
    """
    bank = EstimatorBank(VehicleParams())  # the default policy: E6 is the primary v_y
    _drive(bank, STRAIGHT, 10.0)
    faulty = _drive(bank, replace(STRAIGHT, yaw_rate=fault), 270.0)
    assert all(s.vy_source is Estimator.E6 for s in faulty)
    assert max(abs(s.vy) for s in faulty if s.vy_valid) < 0.5
    assert max(abs(s.vy) for s in faulty) < 20.0 * math.tan(math.radians(5.0)) + 0.31
    assert abs(faulty[-1].vy) < 0.05 and faulty[-1].vy_valid
    healthy = _drive(bank, STRAIGHT, 30.0)
    assert max(abs(s.vy) for s in healthy if s.vy_valid) < 0.5
    assert abs(healthy[-1].vy) < 0.05 and healthy[-1].vy_valid


def test_a_vy_the_tyres_cannot_carry_is_pulled_back_and_flagged():
    """A yaw gyro 5 deg/s off in a steady 0.4 g turn: whatever E6 makes of it stays within
    v_x tan(beta_max), and every step it spends far from E3 is flagged."""
    config = EstimatorConfig()
    bank = EstimatorBank(VehicleParams(), config)
    turn = replace(STRAIGHT, delta_f=0.03, yaw_rate=0.2, ay_m=4.0)
    _drive(bank, turn, 10.0)
    faulty = _drive(bank, replace(turn, yaw_rate=0.2 + math.radians(5.0)), 30.0)
    bound = 20.0 * math.tan(config.vy_beta_max) + 0.3
    assert all(abs(s.vy) <= bound + 1e-9 for s in faulty)
    assert all(abs(s.vy - s.e3_vy) < 1.0 for s in faulty if s.vy_valid)
    assert any(not s.vy_valid for s in faulty)


def test_e5_holds_the_gyro_bias_while_a_y_changes_fast_and_learns_it_again_after():
    """A turn-in at 20 m/s^3: the roll model's transient errors must not become bias."""
    config = EstimatorConfig()
    e5 = RollBiasKF(COEFFS, config)
    rng = np.random.default_rng(6)
    plant = OpenLoopRoll(COEFFS)
    ramp_start, ramp = 1.0, 0.3  # s; 6 m/s^2 in 0.3 s
    held, bias_at_ramp, bias_during = [], None, []
    for k in range(300):
        t = k * DT
        ay = 6.0 * min(max((t - ramp_start) / ramp, 0.0), 1.0)
        p_m = plant.x[1] + GYRO_BIAS + rng.normal(0.0, config.sigma_roll_rate)
        if bias_at_ramp is None and t >= ramp_start + 0.05:
            bias_at_ramp = e5.kf.x[2]  # once the low-passed rate has passed the threshold
        e5.step(ay + rng.normal(0.0, config.sigma_ay), DT, p_m, t < ramp_start)
        plant.step(ay, DT)
        held.append(e5.bias_held)
        if bias_at_ramp is not None and e5.bias_held:
            bias_during.append(e5.kf.x[2])
    held_s = np.array(held).sum() * DT
    assert not any(held[: int(ramp_start / DT)])  # the accelerometer's noise holds nothing
    # held through the ramp and for the hold after it
    assert ramp + config.e5_bias_hold - 0.1 <= held_s <= ramp + config.e5_bias_hold + 0.1
    assert bias_during and all(b == bias_at_ramp for b in bias_during)
    assert e5.kf.x[2] != bias_at_ramp  # learning again once a_y is steady
