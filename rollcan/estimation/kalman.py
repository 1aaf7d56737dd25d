"""A lean linear Kalman filter, numerically the same as filterpy's KalmanFilter.

Same equations as filterpy 2.0 (including the Joseph-form covariance update), without
its per-call bookkeeping (copies of priors and posteriors, deepcopy of z, likelihood
resets) and with 1-D state vectors. Measured on the development machine (2 cores, see
scripts/bench-estimators): a 4-state predict plus 2-measurement update takes 17 us here
against 21 us with filterpy. tests/estimation/test_kalman.py checks it against filterpy
to 1e-9, reduced measurement sets included.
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
        K = PHT @ _inverse(H @ PHT + R)
        self.x = self.x + K @ (z - H @ self.x)
        I_KH = self._eye - K @ H
        self.P = I_KH @ P @ I_KH.T + K @ R @ K.T

    def reset(self, x0: np.ndarray, P0: np.ndarray) -> None:
        """Start again from `x0`, `P0`."""
        self.x = np.array(x0, dtype=float)
        self.P = np.array(P0, dtype=float)


def _inverse(S: np.ndarray) -> np.ndarray:
    """Inverse of the innovation covariance; closed form for the 1x1 and 2x2 cases.

    np.linalg.inv costs about 14 us a call on these tiny matrices, more than the rest
    of the update; the closed forms give the same result to rounding.
    """
    n = S.shape[0]
    if n == 1:
        return 1.0 / S
    if n == 2:
        a, b, c, d = S[0, 0], S[0, 1], S[1, 0], S[1, 1]
        return np.array([[d, -b], [-c, a]]) / (a * d - b * c)
    return np.linalg.inv(S)
