"""The 3-DOF yaw-roll model: steady-state roll and yaw, and its exact discretisation."""

import numpy as np
import pytest
from scipy.linalg import expm
from scipy.signal import cont2discrete

from rollcan.estimation.bank import EstimatorBank
from rollcan.estimation.config import EstimatorConfig
from rollcan.estimation.discretize import zoh
from rollcan.estimation.yaw_roll_kf import YawRollKF
from rollcan.estimation.yaw_roll_model import steady_state, yaw_roll_matrices
from rollcan.vehicle import G, VehicleParams

VEHICLE = VehicleParams()


@pytest.mark.parametrize("vx", [8.0, 15.0, 25.0])
def test_steady_turn_roll_and_yaw_match_closed_forms(vx):
    delta = 0.01
    _vy, r, phi, p = steady_state(VEHICLE, vx, delta)
    ay = r * vx  # steady: dv_y/dt = 0
    v = VEHICLE
    expected_phi = v.M_s * v.h_s * ay / (v.k_phi - v.M_s * G * v.h_s)
    expected_r = vx * delta / (v.wheelbase + v.understeer_gradient() * vx**2)
    assert phi == pytest.approx(expected_phi, rel=1e-9)
    assert r == pytest.approx(expected_r, rel=1e-9)
    assert p == pytest.approx(0.0, abs=1e-12)


def test_understeer_gradient_changes_yaw_gain():
    # An understeering car (C_r b > C_f a) has a smaller yaw gain than a neutral one.
    under = VehicleParams(C_f=120000.0, C_r=180000.0)
    neutral_r = 20.0 * 0.01 / VEHICLE.wheelbase
    _, r, _, _ = steady_state(under, 20.0, 0.01)
    assert under.understeer_gradient() > 0
    assert r < neutral_r


def test_zoh_matches_expm_of_augmented_matrix_and_scipy_cont2discrete():
    A, B = yaw_roll_matrices(VEHICLE, 17.3)
    dt = 0.01
    Ad, Bd = zoh(A, B, dt)
    aug = np.zeros((5, 5))
    aug[:4, :4], aug[:4, 4:] = A, B
    ref = expm(aug * dt)
    np.testing.assert_allclose(Ad, ref[:4, :4], rtol=0, atol=1e-9)
    np.testing.assert_allclose(Bd, ref[:4, 4:], rtol=0, atol=1e-9)
    Ad2, Bd2, *_ = cont2discrete((A, B, np.eye(4), np.zeros((4, 1))), dt, method="zoh")
    np.testing.assert_allclose(Ad, Ad2, rtol=0, atol=1e-9)
    np.testing.assert_allclose(Bd, Bd2, rtol=0, atol=1e-9)


def test_filter_rediscretises_when_vx_moves_to_another_quantum():
    kf = YawRollKF(VEHICLE, EstimatorConfig(vx_quantum=0.05), uses_roll_rate=True)
    Ad_a, *_ = kf.discretised(20.0, 0.01)
    Ad_b, *_ = kf.discretised(20.01, 0.01)  # same quantum
    Ad_c, *_ = kf.discretised(21.0, 0.01)
    assert Ad_a is Ad_b
    exact, _ = zoh(*yaw_roll_matrices(VEHICLE, 21.0), 0.01)
    np.testing.assert_allclose(Ad_c, exact, rtol=0, atol=1e-9)


def test_e1_and_e3_share_one_discretisation_and_filter_as_if_alone():
    config = EstimatorConfig()
    bank = EstimatorBank(VEHICLE, config)
    assert bank.e1.model is bank.e3.model
    shared = [bank.e1, bank.e3]
    alone = [YawRollKF(VEHICLE, config, True), YawRollKF(VEHICLE, config, False)]
    rng = np.random.default_rng(3)
    for k in range(400):
        vx = 15.0 + 0.02 * k  # a new quantum every few steps
        delta, r_m, p_m = rng.normal(0.0, [0.02, 0.1, 0.05])
        for kf in (*shared, *alone):
            kf.step(vx, delta, 0.01, r_m, p_m)
    for a, b in zip(shared, alone, strict=True):
        assert a.kf.x == b.kf.x and a.kf.P == b.kf.P
    quanta = len(bank.e1.model)
    assert quanta == len(alone[0].model) > 100


def test_exact_mode_discretises_every_speed():
    kf = YawRollKF(VEHICLE, EstimatorConfig(vx_quantum=0.0), uses_roll_rate=False)
    Ad, Bd, _ = kf.discretised(20.013, 0.01)
    exact_A, exact_B = zoh(*yaw_roll_matrices(VEHICLE, 20.013), 0.01)
    np.testing.assert_allclose(Ad, exact_A, atol=1e-12)
    np.testing.assert_allclose(Bd, exact_B[:, 0], atol=1e-12)


def test_model_refuses_zero_speed():
    with pytest.raises(ValueError, match="v_x > 0"):
        yaw_roll_matrices(VEHICLE, 0.0)
