"""ISO 8855 signs end to end: a left turn gives positive delta_f, r, a_y and phi."""

import math

import numpy as np

from rollcan.estimation import ALL_INPUTS, EstimatorBank, Inputs
from rollcan.estimation.discretize import zoh
from rollcan.estimation.yaw_roll_model import yaw_roll_matrices
from rollcan.vehicle import G, VehicleParams

VEHICLE = VehicleParams()
DT = 0.01


def test_left_turn_on_the_model_gives_positive_estimates_in_the_bank():
    vx = 15.0
    A, B = yaw_roll_matrices(VEHICLE, vx)
    Ad, Bd = zoh(A, B, DT)
    bank = EstimatorBank(VEHICLE)
    x = np.zeros(4)
    delta = math.radians(2.0)  # left
    for _ in range(400):
        xdot = A @ x + B[:, 0] * delta
        ay = xdot[0] + x[1] * vx  # true lateral acceleration
        ay_m = ay * math.cos(x[2]) + G * math.sin(x[2])
        wheels = vx / math.cos(delta)
        half = x[1] * VEHICLE.track / 2  # the outer wheels faster, as the yaw rate says
        s = bank.step(
            Inputs(
                delta_f=delta,
                wheel_fl=wheels - half,
                wheel_fr=wheels + half,
                wheel_rl=vx - half,
                wheel_rr=vx + half,
                yaw_rate=x[1],
                ay_m=ay_m,
                roll_rate=x[3],
                valid=ALL_INPUTS,
            ),
            DT,
        )
        x = Ad @ x + Bd[:, 0] * delta
    assert x[1] > 0 and ay > 0 and x[2] > 0
    for name in ("e1_r", "e3_r", "e1_phi", "e2_phi", "e3_phi", "e4_phi", "phi", "ltr"):
        assert getattr(s, name) > 0, name
    assert s.rollover_index > 0
    assert abs(s.e1_phi - x[2]) < 0.1 * x[2]
