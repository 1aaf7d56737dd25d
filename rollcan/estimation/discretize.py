"""Exact zero-order-hold discretisation of a linear continuous-time model."""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm


def zoh(A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Discretise dx/dt = A x + B u for a step of `dt` seconds with the input held.

    Returns (Ad, Bd) from the matrix exponential of the augmented matrix
    [[A, B], [0, 0]] * dt (Van Loan), exact for a piecewise-constant input.
    """
    n, m = B.shape
    augmented = np.zeros((n + m, n + m))
    augmented[:n, :n] = A
    augmented[:n, n:] = B
    phi = expm(augmented * dt)
    return phi[:n, :n].copy(), phi[:n, n:].copy()
