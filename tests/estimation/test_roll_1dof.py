"""The 1-DOF roll estimators E2 (KF) and E4 (open loop, eq. 6)."""

import numpy as np
import pytest
from scipy.signal import cont2discrete, dlsim

from rollcan.estimation.config import EstimatorConfig
from rollcan.estimation.roll_1dof import OpenLoopRoll, RollRateKF
from rollcan.vehicle import RollCoefficients, VehicleParams

COEFFS = VehicleParams().roll_coefficients()
DT = 0.01


def test_e2_and_e4_converge_to_the_steady_state_roll_gain():
    ay_m = 3.0
    e2 = RollRateKF(COEFFS, EstimatorConfig())
    e4 = OpenLoopRoll(COEFFS)
    for _ in range(1500):
        e2.step(ay_m, DT, 0.0)  # a steady turn: the gyro reads no roll rate
        e4.step(ay_m, DT)
    expected = COEFFS.d_r1 / COEFFS.c_r2 * ay_m
    v = VehicleParams()
    assert expected == pytest.approx(v.M_s * v.h_s * ay_m / v.k_phi, rel=1e-12)
    assert e4.x[0] == pytest.approx(expected, rel=1e-6)
    assert e2.state[0] == pytest.approx(expected, rel=1e-6)


def test_e4_reproduces_the_transfer_function_response_exactly():
    rng = np.random.default_rng(3)
    ay_m = np.cumsum(rng.normal(0, 0.3, 2000))
    num, den = [COEFFS.d_r1], [1.0, COEFFS.c_r1, COEFFS.c_r2]
    numd, dend, _ = cont2discrete((num, den), DT, method="zoh")
    numd = numd.ravel()
    numd = numd[np.argmax(np.abs(numd) > 1e-12 * np.abs(numd).max()) :]  # leading zero
    _, expected = dlsim((numd, dend, DT), ay_m)
    e4 = OpenLoopRoll(COEFFS)
    got = []
    for u in ay_m:
        got.append(e4.x[0])  # the response at sample k from inputs before k
        e4.step(u, DT)
    np.testing.assert_allclose(got, expected.ravel(), rtol=0, atol=1e-9)


def test_calibrated_coefficients_override_the_physical_ones():
    calibrated = RollCoefficients(d_r1=2.0, c_r1=10.0, c_r2=200.0)
    v = VehicleParams(roll=calibrated)
    assert v.roll_coefficients() is calibrated
    e4 = OpenLoopRoll(v.roll_coefficients())
    for _ in range(2000):
        e4.step(1.0, DT)
    assert e4.x[0] == pytest.approx(0.01, rel=1e-6)
