"""Each plain-float estimator gives the numbers of filterpy (or numpy) run on its own matrices.

The estimators keep their numpy discretisations (`discretised`, `model.at`,
`process_noise`); here filterpy's KalmanFilter is run on those same
matrices and inputs, step by step, and the states must agree to 1e-9.
"""

from __future__ import annotations

import math

import numpy as np
from filterpy.kalman import KalmanFilter

from rollcan.estimation.config import EstimatorConfig
from rollcan.estimation.discretize import zoh
from rollcan.estimation.roll_1dof import OpenLoopRoll, RollRateKF
from rollcan.estimation.roll_bias_kf import RollBiasKF
from rollcan.estimation.speed import SpeedFilter
from rollcan.estimation.yaw_roll_kf import YawRollKF
from rollcan.vehicle import G, VehicleParams

VEHICLE, CONFIG, DT, STEPS = VehicleParams(), EstimatorConfig(), 0.01, 2000


def _reference(x0: np.ndarray, P0: np.ndarray) -> KalmanFilter:
    ref = KalmanFilter(dim_x=x0.size, dim_z=1, dim_u=1)
    ref.x, ref.P = x0.reshape(-1, 1).copy(), P0.copy()
    return ref


def _predict(ref: KalmanFilter, F, B, Q, u: float) -> None:
    ref.predict(u=np.array([[u]]), B=B.reshape(-1, 1), F=F, Q=Q)


def _update(ref: KalmanFilter, z: float, h, r: float) -> None:
    ref.update(np.array([[z]]), R=np.array([[r]]), H=np.array([h], dtype=float))


def _update_holding(ref: KalmanFilter, z: float, h, r: float, hold: int) -> None:
    """filterpy's update with the gain of state `hold` set to 0 (a Schmidt update; filterpy
    has none), in the Joseph form filterpy uses."""
    h = np.array(h, dtype=float)
    P, x = ref.P, ref.x[:, 0]
    k = P @ h / (h @ P @ h + r)
    k[hold] = 0.0
    i_kh = np.eye(x.size) - np.outer(k, h)
    ref.x = (x + k * (z - h @ x)).reshape(-1, 1)
    ref.P = i_kh @ P @ i_kh.T + r * np.outer(k, k)


def _close(state: np.ndarray, ref: KalmanFilter) -> None:
    np.testing.assert_allclose(state, ref.x[:, 0], rtol=1e-9, atol=1e-12)


def test_e1_and_e3_match_filterpy_through_speed_changes_and_missing_measurements():
    rng = np.random.default_rng(1)
    for uses_roll_rate in (True, False):
        kf = YawRollKF(VEHICLE, CONFIG, uses_roll_rate=uses_roll_rate)
        kf.hold(0.05, 0.01, 0.0)
        ref = _reference(np.array([0.0, 0.05, 0.01, 0.0]), kf._P0)
        for k in range(STEPS):
            vx = 15.0 + 10.0 * math.sin(k / 300.0)  # crosses many v_x quanta
            delta = 0.03 * math.sin(k / 40.0)
            r_m = 0.2 * math.sin(k / 40.0) + rng.normal(0.0, 0.003) if k % 7 else None
            p_m = 0.05 * math.sin(k / 40.0) + rng.normal(0.0, 0.003) if k % 5 else None
            kf.step(vx, delta, DT, r_m, p_m)
            Ad, Bd, Qd = kf.discretised(vx, DT)
            _predict(ref, Ad, Bd, Qd, delta)
            if r_m is not None:
                _update(ref, r_m, [0, 1, 0, 0], CONFIG.sigma_yaw_rate**2)
            if uses_roll_rate and p_m is not None:
                _update(ref, p_m, [0, 0, 0, 1], CONFIG.sigma_roll_rate**2)
            _close(kf.state, ref)


def test_e2_and_e4_match_filterpy_and_numpy():
    rng = np.random.default_rng(2)
    coeffs = VEHICLE.roll_coefficients()
    e2, e4 = RollRateKF(coeffs, CONFIG), OpenLoopRoll(coeffs)
    ref = _reference(np.zeros(2), e2._P0)
    x4 = np.zeros(2)
    for k in range(STEPS):
        dt = DT if k < STEPS // 2 else 0.02  # a change of step size re-discretises
        ay = 4.0 * math.sin(k / 50.0) + rng.normal(0.0, 0.08)
        p_m = 0.05 * math.cos(k / 50.0) + rng.normal(0.0, 0.003) if k % 3 else None
        e2.step(ay, dt, p_m)
        e4.step(ay, dt)
        Ad, Bd = e2.model.at(dt)
        _predict(ref, Ad, Bd, e2.process_noise(dt), ay)
        if p_m is not None:
            _update(ref, p_m, [0, 1], CONFIG.sigma_roll_rate**2)
        _close(e2.state, ref)
        x4 = Ad @ x4 + Bd * ay
        np.testing.assert_allclose(np.array(e4.x), x4, rtol=1e-9, atol=1e-12)


def test_e5_matches_filterpy_with_gyro_and_straight_updates():
    """Through turns that start with a jump of a_y,m: the gyro's bias held after each."""
    rng = np.random.default_rng(3)
    held_steps = 0
    e5 = RollBiasKF(VEHICLE.roll_coefficients(), CONFIG)
    ref = _reference(np.zeros(4), e5._P0)
    r_straight = CONFIG.sigma_ay**2 + CONFIG.straight_ay_sigma**2
    if CONFIG.road_tilt:  # a cross slope that stays: one error for its time, not per step
        slope = (G * math.sin(CONFIG.straight_cross_slope)) ** 2
        r_straight += slope * CONFIG.straight_cross_slope_time / DT
    for k in range(STEPS):
        ay = 0.05 + (3.0 * math.sin(k / 60.0) if k % 400 > 200 else 0.0) + rng.normal(0, 0.08)
        p_m = 0.003 + rng.normal(0.0, 0.003) if k % 4 else None
        straight = k % 400 <= 200
        e5.step(ay, DT, p_m, straight)
        Ad, Bd, Q = e5.discretised(DT)
        _predict(ref, Ad, Bd, Q, ay)
        if p_m is not None and e5.bias_held:
            _update_holding(ref, p_m, [0, 1, 1, 0], CONFIG.sigma_roll_rate**2, hold=2)
            held_steps += 1
        elif p_m is not None:
            _update(ref, p_m, [0, 1, 1, 0], CONFIG.sigma_roll_rate**2)
        if straight:
            _update(ref, ay, [0, 0, 0, 1], r_straight)
        _close(e5.state, ref)
    assert 0 < held_steps < STEPS / 2


def test_speed_filter_matches_the_numpy_recursion():
    f = SpeedFilter(CONFIG.speed_filter_hz, CONFIG.speed_filter_zeta, CONFIG.speed_filter_dv1)
    Ad, Bd = zoh(f._A, f._B, DT)
    z = None
    for k in range(STEPS):
        vx = 20.0 + 3.0 * math.sin(k / 100.0) + (2.0 if k % 97 == 0 else 0.0)
        out = f.step(vx, DT)
        z = np.array([vx / f.c_v2, 0.0]) if z is None else z
        z = Ad @ z + Bd[:, 0] * vx
        assert math.isclose(out, float(f._C @ z), rel_tol=1e-12)


def test_a_live_loops_wobbling_dt_reuses_one_discretisation_with_the_same_numbers():
    """dt = deadline_k - deadline_k-1 of a monotonic clock differs in its last bits."""
    coeffs = VEHICLE.roll_coefficients()
    e2 = RollRateKF(coeffs, CONFIG)
    e5 = RollBiasKF(coeffs, CONFIG)
    e1 = YawRollKF(VEHICLE, CONFIG, uses_roll_rate=True)
    ref2 = _reference(np.zeros(2), e2._P0)
    ref5 = _reference(np.zeros(4), e5._P0)
    ref1 = _reference(np.zeros(4), e1._P0)
    start = 2817.123456  # s of uptime, where a float's last bit is ~5e-13 s
    for k in range(1, 200):
        dt = (start + k * 0.01) - (start + (k - 1) * 0.01)
        ay, p_m, r_m, delta = 3.0 * math.sin(k / 30), 0.01 * math.cos(k / 30), 0.1, 0.01
        e2.step(ay, dt, p_m)
        e5.step(ay, dt, p_m, False)
        e1.step(20.0, delta, dt, r_m, p_m)
        # The reference is discretised afresh at every step's own dt.
        fresh2, fresh5 = RollRateKF(coeffs, CONFIG), RollBiasKF(coeffs, CONFIG)
        Ad, Bd = fresh2.model.at(dt)
        _predict(ref2, Ad, Bd, fresh2.process_noise(dt), ay)
        _update(ref2, p_m, [0, 1], CONFIG.sigma_roll_rate**2)
        _predict(ref5, *fresh5.discretised(dt), ay)
        if e5.bias_held:  # a_y,m's turns are fast enough to hold the gyro's bias
            _update_holding(ref5, p_m, [0, 1, 1, 0], CONFIG.sigma_roll_rate**2, hold=2)
        else:
            _update(ref5, p_m, [0, 1, 1, 0], CONFIG.sigma_roll_rate**2)
        fresh1 = YawRollKF(VEHICLE, CONFIG, uses_roll_rate=True)
        _predict(ref1, *fresh1.discretised(20.0, dt), delta)
        _update(ref1, r_m, [0, 1, 0, 0], CONFIG.sigma_yaw_rate**2)
        _update(ref1, p_m, [0, 0, 0, 1], CONFIG.sigma_roll_rate**2)
        _close(e2.state, ref2)
        _close(e5.state, ref5)
        _close(e1.state, ref1)
    assert len(e2.model.cache) == 1
    assert len(e5.discretisations) == 1
    assert len(e1.model) == 1


def test_a_constant_dt_gives_exactly_the_fresh_discretisation():
    e2 = RollRateKF(VEHICLE.roll_coefficients(), CONFIG)
    e2.step(1.0, 0.02, None)
    e2.step(1.0, 0.01, None)
    Ad, Bd = e2.model.at(0.01)
    exact_A, exact_B = zoh(e2.model.A, e2.model.B, 0.01)
    assert Ad.tolist() == exact_A.tolist() and Bd.tolist() == exact_B[:, 0].tolist()
