"""Longitudinal speed (8)-(9) and the leaky lateral-velocity integrators (7), (10)."""

import math
from dataclasses import replace

import numpy as np
import pytest

from rollcan.estimation import (
    ALL_INPUTS,
    Estimator,
    EstimatorBank,
    EstimatorConfig,
    Input,
    Inputs,
)
from rollcan.estimation.lateral_velocity import MAX_ROAD_WHEEL_ANGLE, LeakyIntegrator, no_slip_vy
from rollcan.estimation.speed import SpeedFilter, wheel_speed_vx
from rollcan.vehicle import DrivenAxle, VehicleParams

DT = 0.01


def test_speed_filter_has_unity_dc_gain_and_follows_a_ramp_without_lag():
    f = SpeedFilter(natural_hz=2.0, zeta=0.7, dv1=None)
    assert f.d_v2 / f.c_v2 == 1.0  # H(0)
    f.step(0.0, DT)
    for _ in range(500):
        out = f.step(12.5, DT)
    assert out == pytest.approx(12.5, rel=1e-9)
    # A constant deceleration of 5 m/s^2: with d_v1 = c_v1 there is no steady-state lag.
    f = SpeedFilter(natural_hz=2.0, zeta=0.7, dv1=None)
    for k in range(600):
        v = 25.0 - 5.0 * k * DT
        out = f.step(v, DT)
    assert out == pytest.approx(v, abs=0.05)
    lagging = SpeedFilter(natural_hz=2.0, zeta=0.7, dv1=0.0)
    for k in range(600):
        lag_out = lagging.step(25.0 - 5.0 * k * DT, DT)
    assert abs(lag_out - v) > 0.3  # the plain low-pass lags by 2 zeta / w * 5 m/s^2


def test_speed_filter_rejects_a_wheel_slip_spike():
    f = SpeedFilter(natural_hz=2.0, zeta=0.7)
    peak = 0.0
    for k in range(300):
        v = 20.0 + (6.0 if 100 <= k < 110 else 0.0)  # 0.1 s wheel spin-up of 6 m/s
        peak = max(peak, f.step(v, DT) - 20.0)
    assert peak < 0.6 * 6.0  # a 2 Hz low-pass passes little of a 0.1 s spike


def test_wheel_speed_uses_undriven_wheels_with_steer_correction():
    inputs = Inputs(
        delta_f=0.1, wheel_fl=20.0, wheel_fr=22.0, wheel_rl=30.0, wheel_rr=30.0, valid=ALL_INPUTS
    )
    vx, plain = wheel_speed_vx(inputs, ALL_INPUTS, DrivenAxle.REAR)
    assert vx == pytest.approx(21.0 * math.cos(0.1))
    assert plain == pytest.approx(21.0)
    vx, _ = wheel_speed_vx(inputs, ALL_INPUTS, DrivenAxle.FRONT)
    assert vx == pytest.approx(30.0)
    # Front wheels both invalid on a rear-drive car: fall back to the rear axle.
    usable = ALL_INPUTS & ~(Input.WHEEL_FL | Input.WHEEL_FR)
    vx, _ = wheel_speed_vx(inputs, usable, DrivenAxle.REAR)
    assert vx == pytest.approx(30.0)
    assert wheel_speed_vx(inputs, Input.STEER, DrivenAxle.ALL) == (None, None)


@pytest.mark.parametrize("tau", [0.5, 2.0, 5.0])
def test_leaky_integrator_stays_bounded_under_constant_bias(tau):
    bias = 0.05
    integ = LeakyIntegrator(tau)
    values = [integ.step(bias, DT) for _ in range(int(20 * tau / DT))]
    assert max(values) <= bias * tau * (1 + 1e-12)
    assert values[-1] == pytest.approx(bias * tau, rel=1e-6)


def test_bank_lateral_velocity_bounded_under_accelerometer_bias_when_driving_straight():
    config = EstimatorConfig(tau_vy_old=2.0, tau_vy_new=3.0)
    bank = EstimatorBank(VehicleParams(), config)
    bias = 0.05
    straight = Inputs(
        wheel_fl=20.0, wheel_fr=20.0, wheel_rl=20.0, wheel_rr=20.0, ay_m=bias, valid=ALL_INPUTS
    )
    olds, news = [], []
    for _ in range(3000):
        s = bank.step(straight, DT)
        olds.append(s.vy_old)
        news.append(s.vy_new)
    assert max(np.abs(olds)) <= bias * config.tau_vy_old * (1 + 1e-9)
    # The new method removes the part of the bias that the roll estimate explains (g sin phi).
    assert max(np.abs(news)) <= bias * config.tau_vy_new * (1 + 1e-9)


def _crawl(vehicle: VehicleParams, vx: float, delta: float) -> Inputs:
    """A steady no-slip turn at `vx` m/s with road-wheel angle `delta` rad: each wheel
    at the speed its own radius about the turn's centre gives."""
    wheelbase = vehicle.a + vehicle.b
    r = vx * math.tan(delta) / wheelbase
    half = vehicle.track / 2
    front = math.hypot(vx, r * vehicle.a)  # along the steered wheel
    return Inputs(
        delta_f=delta,
        wheel_fl=(front - r * half) / math.cos(delta),
        wheel_fr=(front + r * half) / math.cos(delta),
        wheel_rl=vx - r * half,
        wheel_rr=vx + r * half,
        yaw_rate=r,
        ay_m=r * vx,
        ax_m=0.0,
        roll_rate=0.0,
        valid=ALL_INPUTS,
    )


@pytest.mark.parametrize("primary", ["rollcan", "paper"])
@pytest.mark.parametrize("delta", [0.5, -0.35])
def test_below_the_minimum_speed_every_v_y_is_the_no_slip_kinematics(primary, delta):
    vehicle = VehicleParams()
    bank = EstimatorBank(vehicle, EstimatorConfig(primary=primary))
    inputs = _crawl(vehicle, 2.0, delta)
    for _ in range(300):
        s = bank.step(inputs, DT)
    kinematic = vehicle.b * inputs.yaw_rate  # the rear axle moves along itself
    assert s.low_speed and abs(kinematic) > 0.25
    assert s.vy_source is Estimator.KINEMATIC and s.vy_valid
    for name in ("vy", "e6_vy", "vy_new", "vy_old", "e1_vy", "e3_vy"):
        assert getattr(s, name) == pytest.approx(kinematic, abs=0.01), name


def test_without_a_yaw_rate_the_kinematics_come_from_the_steering():
    vehicle = VehicleParams()
    bank = EstimatorBank(vehicle)
    inputs = replace(_crawl(vehicle, 2.0, 0.4), valid=ALL_INPUTS & ~Input.YAW_RATE)
    for _ in range(100):
        s = bank.step(inputs, DT)
    expected = 2.0 * vehicle.b / (vehicle.a + vehicle.b) * math.tan(0.4)
    assert s.vy_source is Estimator.KINEMATIC
    assert s.vy == pytest.approx(expected, abs=0.02)


def test_no_slip_v_y_is_held_to_what_full_lock_allows():
    # a yaw gyro stuck at 1 rad/s: at 1 m/s no steering reaches it
    vy = no_slip_vy(1.0, None, 1.0, 1.2, 1.3)
    assert vy == pytest.approx(1.3 / 2.5 * math.tan(MAX_ROAD_WHEEL_ANGLE))
    assert no_slip_vy(0.01, None, 0.0, 1.2, 1.3) == 0.0  # standstill: a gyro bias is no slip
    assert no_slip_vy(None, None, 2.0, 1.2, 1.3) is None


def test_the_integrations_take_over_from_the_kinematics_without_a_jump():
    vehicle = VehicleParams()
    bank = EstimatorBank(vehicle)
    inputs = _crawl(vehicle, 2.0, 0.3)
    for _ in range(200):
        s = bank.step(inputs, DT)
    # pull away, still turning: through the minimum speed v_y may not jump
    last, biggest = s.vy, 0.0
    for k in range(300):
        s = bank.step(_crawl(vehicle, 2.0 + 0.01 * k, 0.3), DT)
        biggest = max(biggest, abs(s.vy - last))
        last = s.vy
    assert s.vy_source is Estimator.E6 and not s.low_speed
    assert biggest < 0.02  # m/s in one step
