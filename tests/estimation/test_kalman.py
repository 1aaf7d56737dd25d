"""The lean Kalman filter gives filterpy's numbers to 1e-9."""

import numpy as np
from filterpy.kalman import KalmanFilter

from rollcan.estimation.kalman import LinearKalmanFilter


def test_lean_filter_matches_filterpy_including_reduced_measurement_sets():
    rng = np.random.default_rng(7)
    n = 4
    F = np.eye(n) + rng.normal(0, 0.05, (n, n))
    B = rng.normal(0, 0.1, (n, 1))
    Q = np.diag(rng.uniform(1e-4, 1e-2, n))
    H_full = np.array([[0, 1.0, 0, 0], [0, 0, 0, 1.0]])
    R_full = np.diag([1e-3, 2e-3])
    x0, P0 = rng.normal(0, 1, n), np.eye(n) * 0.5

    ref = KalmanFilter(dim_x=n, dim_z=2, dim_u=1)
    ref.x, ref.P = x0.reshape(n, 1).copy(), P0.copy()
    lean = LinearKalmanFilter(x0, P0)
    for k in range(300):
        u = np.array([[np.sin(0.05 * k)]])
        ref.predict(u=u, B=B, F=F, Q=Q)
        lean.predict(F, Q, (B @ u)[:, 0])
        z = rng.normal(0, 1, 2)
        if k % 3 == 0:  # both measurements
            ref.update(z.reshape(2, 1), R=R_full, H=H_full)
            lean.update(z, H_full, R_full)
        elif k % 3 == 1:  # only the first: a reduced measurement set
            ref.update(z[:1].reshape(1, 1), R=R_full[:1, :1], H=H_full[:1])
            lean.update(z[:1], H_full[:1], R_full[:1, :1])
        # k % 3 == 2: predict only
        np.testing.assert_allclose(lean.x, ref.x[:, 0], rtol=0, atol=1e-9)
        np.testing.assert_allclose(lean.P, ref.P, rtol=0, atol=1e-9)
