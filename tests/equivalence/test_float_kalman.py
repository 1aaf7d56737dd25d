"""The plain-float Kalman filters give filterpy's numbers (functional, not timed)."""

from __future__ import annotations

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter

from rollcan.estimation.config import EstimatorConfig
from rollcan.estimation.kalman import (
    FloatKalmanFilter2,
    FloatKalmanFilter4,
    flat,
    packed,
    unpacked,
)
from rollcan.estimation.roll_1dof import RollRateKF
from rollcan.estimation.yaw_roll_kf import YawRollKF
from rollcan.vehicle import VehicleParams

STEPS = 3000


def _filterpy(F, B, Q, x0, P0, dim_z):
    ref = KalmanFilter(dim_x=F.shape[0], dim_z=dim_z, dim_u=1)
    ref.F, ref.B, ref.Q = F, B.reshape(-1, 1), Q
    ref.x, ref.P = x0.reshape(-1, 1).copy(), P0.copy()
    return ref


def _compare(fast, ref, n):
    np.testing.assert_allclose(np.array(fast.x), ref.x[:, 0], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(unpacked(fast.P, n), ref.P, rtol=1e-9, atol=1e-15)


@pytest.mark.parametrize(
    "rows", [(1,), (3,), (1, 3)], ids=["z=r", "z=p", "z=[r,p] (sequential vs batch)"]
)
def test_four_states_match_filterpy_on_the_yaw_roll_model(rows):
    """E1/E3's matrices at 20 m/s, random inputs and measurements, 3,000 steps."""
    vehicle, config = VehicleParams(), EstimatorConfig()
    Ad, Bd, Qd = YawRollKF(vehicle, config, uses_roll_rate=True).discretised(20.0, 0.01)
    r = {1: config.sigma_yaw_rate**2, 3: config.sigma_roll_rate**2}
    P0 = np.diag([0.5, 0.05, 0.03, 0.08]) ** 2
    x0 = np.array([0.1, -0.02, 0.01, 0.0])
    ref = _filterpy(Ad, Bd, Qd, x0, P0, len(rows))
    ref.H = np.eye(4)[list(rows)]
    ref.R = np.diag([r[i] for i in rows])
    fast = FloatKalmanFilter4(tuple(x0), packed(P0))
    F, Q = flat(Ad), packed(Qd)
    rng = np.random.default_rng(3)
    for _ in range(STEPS):
        u = rng.normal(0.0, 0.03)
        z = rng.normal(0.0, 0.2, len(rows))
        ref.predict(u=np.array([[u]]))
        ref.update(z.reshape(-1, 1))
        fast.predict(F, Q, tuple(float(b) * u for b in Bd))
        for row, zi in zip(rows, z, strict=True):
            fast.update(tuple(np.eye(4)[row]), float(zi), r[row])
    _compare(fast, ref, 4)


def test_four_states_match_filterpy_with_a_non_unit_measurement_row():
    """E5's gyro row h = [0, 1, 1, 0] and its straight pseudo-measurement, both each step."""
    rng = np.random.default_rng(8)
    A = rng.normal(0.0, 0.02, (4, 4)) + np.eye(4) * 0.98
    B = rng.normal(0.0, 0.01, 4)
    Q = np.diag([1e-6, 1e-4, 1e-8, 1e-7])
    P0 = np.diag([0.03, 0.08, 0.01, 0.2]) ** 2
    ref = _filterpy(A, B, Q, np.zeros(4), P0, 1)
    fast = FloatKalmanFilter4((0.0, 0.0, 0.0, 0.0), packed(P0))
    h_gyro, h_straight = (0.0, 1.0, 1.0, 0.0), (0.0, 0.0, 0.0, 1.0)
    for _ in range(STEPS):
        u = rng.normal()
        ref.predict(u=np.array([[u]]))
        fast.predict(flat(A), packed(Q), tuple(float(b) * u for b in B))
        for h, r in ((h_gyro, 1e-5), (h_straight, 1e-2)):
            z = rng.normal(0.0, 0.1)
            ref.update(np.array([[z]]), R=np.array([[r]]), H=np.array([h]))
            fast.update(h, z, r)
    _compare(fast, ref, 4)


@pytest.mark.parametrize("hold", [0, 1, 2, 3])
def test_a_held_state_keeps_its_estimate_and_variance(hold):
    """The consider update is the Joseph form with the held state's gain set to 0."""
    rng = np.random.default_rng(11 + hold)
    root = rng.normal(0.0, 0.1, (4, 4))
    P = root @ root.T + np.eye(4) * 1e-3
    x = rng.normal(0.0, 0.1, 4)
    h, z, r = np.array([0.0, 1.0, 1.0, 0.0]), 0.3, 1e-3
    fast = FloatKalmanFilter4(tuple(x), packed(P))
    fast.update(tuple(h), z, r, hold=hold)
    k = P @ h / (h @ P @ h + r)
    k[hold] = 0.0
    i_kh = np.eye(4) - np.outer(k, h)
    expected_P = i_kh @ P @ i_kh.T + r * np.outer(k, k)
    np.testing.assert_allclose(np.array(fast.x), x + k * (z - h @ x), rtol=1e-12)
    np.testing.assert_allclose(unpacked(fast.P, 4), expected_P, rtol=1e-9, atol=1e-15)
    assert fast.x[hold] == x[hold]
    assert unpacked(fast.P, 4)[hold, hold] == pytest.approx(P[hold, hold], rel=1e-12)
    others = [i for i in range(4) if i != hold]
    assert all(fast.x[i] != x[i] for i in others if k[i] != 0.0)


def test_two_states_match_filterpy_on_the_roll_model():
    """E2's matrices, a_y,m input and roll-rate measurement, 3,000 steps."""
    config = EstimatorConfig()
    e2 = RollRateKF(VehicleParams().roll_coefficients(), config)
    Ad, Bd = e2.model.at(0.01)
    Q = e2.process_noise(0.01)
    P0 = np.diag([0.03, 0.08]) ** 2
    ref = _filterpy(Ad, Bd, Q, np.zeros(2), P0, 1)
    ref.H, ref.R = np.array([[0.0, 1.0]]), np.array([[config.sigma_roll_rate**2]])
    fast = FloatKalmanFilter2((0.0, 0.0), packed(P0))
    rng = np.random.default_rng(5)
    for _ in range(STEPS):
        u, z = rng.normal(0.0, 4.0), rng.normal(0.0, 0.05)
        ref.predict(u=np.array([[u]]))
        ref.update(np.array([[z]]))
        fast.predict(flat(Ad), packed(Q), (float(Bd[0]) * u, float(Bd[1]) * u))
        fast.update((0.0, 1.0), z, config.sigma_roll_rate**2)
    _compare(fast, ref, 2)


def test_packing_round_trips():
    P = np.array([[4.0, 1.0, 0.5], [1.0, 3.0, 0.2], [0.5, 0.2, 2.0]])
    assert unpacked(packed(P), 3).tolist() == P.tolist()
    assert flat(P) == tuple(P.ravel().tolist())
