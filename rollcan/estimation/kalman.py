"""A lean linear Kalman filter, numerically the same as filterpy's KalmanFilter.

filterpy's `KalmanFilter.predict`/`update` cost about 60-70 us per call pair for a 4-state
filter on these machines, mostly per-call bookkeeping (copies of priors and posteriors,
deepcopy of z, likelihood resets). The estimator bank runs three filters every 10 ms, so
this class keeps the same equations (including the Joseph-form covariance update) and
drops the bookkeeping. tests/estimation/test_kalman.py checks it against filterpy to 1e-9.
"""

from __future__ import annotations

import numpy as np


class LinearKalmanFilter:
    """State `x` (n,) and covariance `P` (n, n); matrices are passed per call."""

    __slots__ = ("P", "_eye", "x")

    def __init__(self, x0: np.ndarray, P0: np.ndarray) -> None:
        self.x = np.array(x0, dtype=float)
        self.P = np.array(P0, dtype=float)
        self._eye = np.eye(self.x.size)

    def predict(self, F: np.ndarray, Q: np.ndarray, Bu: np.ndarray | None = None) -> None:
        """x = F x + B u (with `Bu` = B u precomputed), P = F P F' + Q."""
        x = F @ self.x
        if Bu is not None:
            x += Bu
        self.x = x
        self.P = F @ self.P @ F.T + Q

    def update(self, z: np.ndarray, H: np.ndarray, R: np.ndarray) -> None:
        """Measurement update with z = H x + v, v ~ N(0, R); Joseph-form covariance."""
        P = self.P
        PHT = P @ H.T
        S = H @ PHT + R
        K = PHT @ np.linalg.inv(S)
        self.x = self.x + K @ (z - H @ self.x)
        I_KH = self._eye - K @ H
        self.P = I_KH @ P @ I_KH.T + K @ R @ K.T

    def reset(self, x0: np.ndarray, P0: np.ndarray) -> None:
        """Start again from `x0`, `P0`."""
        self.x = np.array(x0, dtype=float)
        self.P = np.array(P0, dtype=float)
