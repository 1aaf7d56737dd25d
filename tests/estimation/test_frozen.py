"""Frozen sensors: a value that repeats to the bit while the car moves is not used."""

from __future__ import annotations

import math

import numpy as np

from rollcan.estimation import ALL_INPUTS, EstimatorBank, Input, Inputs
from rollcan.estimation.frozen import FROZEN_AFTER
from rollcan.vehicle import VehicleParams

DT = 0.01


def _inputs(k: int, rng: np.random.Generator, yaw: float | None = None) -> Inputs:
    t = k * DT
    delta = 0.06 * math.sin(2 * math.pi * 0.5 * t)
    ay = 20.0 * 20.0 * delta / 2.5
    return Inputs(
        delta_f=delta,
        wheel_fl=20.0, wheel_fr=20.0, wheel_rl=20.0, wheel_rr=20.0,
        yaw_rate=(ay / 20.0 + rng.normal(0, 0.0035)) if yaw is None else yaw,
        ay_m=ay + rng.normal(0, 0.08),
        roll_rate=rng.normal(0, 0.0035),
        valid=ALL_INPUTS,
    )  # fmt: skip


def test_a_stuck_yaw_gyro_is_not_used_and_reported_until_it_moves_again():
    rng = np.random.default_rng(1)
    bank = EstimatorBank(VehicleParams())
    for k in range(500):
        s = bank.step(_inputs(k, rng), DT)
        assert not s.frozen
    stuck = []
    for k in range(500, 800):  # the gyro repeats its last value, still marked valid
        stuck.append(bank.step(_inputs(k, rng, yaw=0.1234), DT))
    n = round(FROZEN_AFTER / DT)
    assert not any(s.frozen for s in stuck[: n - 1])
    assert all(s.frozen == Input.YAW_RATE and not s.used & Input.YAW_RATE for s in stuck[n + 1 :])
    s = bank.step(_inputs(800, rng), DT)
    assert not s.frozen and s.used & Input.YAW_RATE


def test_a_quiet_sensor_on_a_car_at_rest_is_not_called_frozen():
    bank = EstimatorBank(VehicleParams())
    still = Inputs(wheel_fl=0.0, wheel_fr=0.0, wheel_rl=0.0, wheel_rr=0.0, valid=ALL_INPUTS)
    for _ in range(1000):  # every value exact and constant: the car does not move either
        s = bank.step(still, DT)
    assert not s.frozen
