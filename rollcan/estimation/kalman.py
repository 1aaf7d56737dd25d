"""Lean linear Kalman filters on Python floats, numerically the same as filterpy's.

filterpy 2.0's KalmanFilter is the reference: for 2 to 4 states most of its predict plus
update is per-call bookkeeping and numpy overhead on tiny matrices. The filters here write
out the same equations (Joseph-form update included) at a fraction of the cost
(docs/performance.md). tests/equivalence/test_float_kalman.py checks them against filterpy to 1e-9.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Generic, TypeVar

import numpy as np

T = TypeVar("T")


# Plain-float filters for the bank's hot path. Each numpy call on a 2x2..4x4 matrix costs
# far more than its arithmetic, and a 4-state predict plus two updates is some 20 calls;
# the same arithmetic written out on Python floats is several times cheaper
# (docs/performance.md). Covariances are stored packed
# (upper triangle, row by row) and kept exactly symmetric. Measurements are scalar: the
# bank's noise covariances are diagonal, so sequential scalar updates give the batch
# update's result. Each update is filterpy's Joseph form, written out for a scalar z.
# tests/equivalence/test_float_kalman.py checks both against filterpy's KalmanFilter to 1e-9.

Vec2 = tuple[float, float]
Sym2 = tuple[float, float, float]  # (p00, p01, p11)
Vec4 = tuple[float, float, float, float]
Sym4 = tuple[float, float, float, float, float, float, float, float, float, float]
"""(p00, p01, p02, p03, p11, p12, p13, p22, p23, p33)"""


def flat(a: np.ndarray) -> tuple[float, ...]:
    """A numpy vector or matrix as a row-major tuple of Python floats."""
    return tuple(float(v) for v in np.asarray(a, dtype=float).ravel())


def packed(P: np.ndarray) -> tuple[float, ...]:
    """The upper triangle of symmetric `P`, row by row, as Python floats."""
    P = np.asarray(P, dtype=float)
    n = P.shape[0]
    return tuple(float(P[i, j]) for i in range(n) for j in range(i, n))


def packed2(P: np.ndarray) -> Sym2:
    """A symmetric 2 x 2 `P` packed (p00, p01, p11)."""
    p00, p01, p11 = packed(P)
    return (p00, p01, p11)


def packed4(P: np.ndarray) -> Sym4:
    """A symmetric 4 x 4 `P` packed (upper triangle, row by row)."""
    p00, p01, p02, p03, p11, p12, p13, p22, p23, p33 = packed(P)
    return (p00, p01, p02, p03, p11, p12, p13, p22, p23, p33)


def unpacked(p: tuple[float, ...], n: int) -> np.ndarray:
    """The full (n, n) matrix of a packed symmetric covariance."""
    P = np.zeros((n, n))
    k = 0
    for i in range(n):
        for j in range(i, n):
            P[i, j] = P[j, i] = p[k]
            k += 1
    return P


class FloatKalmanFilter2:
    """A 2-state Kalman filter on Python floats: `x` (x0, x1), `P` packed (p00, p01, p11)."""

    __slots__ = ("P", "x")

    def __init__(self, x0: Vec2, P0: Sym2) -> None:
        self.x = x0
        self.P = P0

    def predict(self, F: tuple[float, ...], Q: Sym2, bu: Vec2) -> None:
        """x = F x + B u (`bu` = B u), P = F P F' + Q; F row-major (f00, f01, f10, f11)."""
        f00, f01, f10, f11 = F
        x0, x1 = self.x
        p00, p01, p11 = self.P
        self.x = (f00 * x0 + f01 * x1 + bu[0], f10 * x0 + f11 * x1 + bu[1])
        m00 = f00 * p00 + f01 * p01
        m01 = f00 * p01 + f01 * p11
        m10 = f10 * p00 + f11 * p01
        m11 = f10 * p01 + f11 * p11
        self.P = (
            m00 * f00 + m01 * f01 + Q[0],
            m00 * f10 + m01 * f11 + Q[1],
            m10 * f10 + m11 * f11 + Q[2],
        )

    def update(self, h: Vec2, z: float, r: float) -> None:
        """Scalar measurement z = h x + v, v ~ N(0, r)."""
        h0, h1 = h
        x0, x1 = self.x
        p00, p01, p11 = self.P
        ph0 = p00 * h0 + p01 * h1
        ph1 = p01 * h0 + p11 * h1
        s = h0 * ph0 + h1 * ph1 + r
        k0, k1 = ph0 / s, ph1 / s
        y = z - (h0 * x0 + h1 * x1)
        self.x = (x0 + k0 * y, x1 + k1 * y)
        # Joseph form (I - k h') P (I - k h')' + k r k' = P - k ph' - w k' + r k k' with
        # w = (I - k h') P h = ph - k (s - r).
        w0, w1 = ph0 - k0 * (s - r), ph1 - k1 * (s - r)
        self.P = (
            p00 - k0 * ph0 - w0 * k0 + r * k0 * k0,
            p01 - k0 * ph1 - w0 * k1 + r * k0 * k1,
            p11 - k1 * ph1 - w1 * k1 + r * k1 * k1,
        )


class FloatKalmanFilter4:
    """A 4-state Kalman filter on Python floats: `x` 4-tuple, `P` packed upper triangle."""

    __slots__ = ("P", "x")

    def __init__(self, x0: Vec4, P0: Sym4) -> None:
        self.x = x0
        self.P = P0

    def predict(self, F: tuple[float, ...], Q: Sym4, bu: Vec4) -> None:
        """x = F x + B u (`bu` = B u), P = F P F' + Q; F row-major, 16 floats."""
        f00, f01, f02, f03, f10, f11, f12, f13, f20, f21, f22, f23, f30, f31, f32, f33 = F
        x0, x1, x2, x3 = self.x
        p00, p01, p02, p03, p11, p12, p13, p22, p23, p33 = self.P
        self.x = (
            f00 * x0 + f01 * x1 + f02 * x2 + f03 * x3 + bu[0],
            f10 * x0 + f11 * x1 + f12 * x2 + f13 * x3 + bu[1],
            f20 * x0 + f21 * x1 + f22 * x2 + f23 * x3 + bu[2],
            f30 * x0 + f31 * x1 + f32 * x2 + f33 * x3 + bu[3],
        )
        # M = F P (P's columns: (p00 p01 p02 p03), (p01 p11 p12 p13), (p02 p12 p22 p23), ...)
        m00 = f00 * p00 + f01 * p01 + f02 * p02 + f03 * p03
        m01 = f00 * p01 + f01 * p11 + f02 * p12 + f03 * p13
        m02 = f00 * p02 + f01 * p12 + f02 * p22 + f03 * p23
        m03 = f00 * p03 + f01 * p13 + f02 * p23 + f03 * p33
        m10 = f10 * p00 + f11 * p01 + f12 * p02 + f13 * p03
        m11 = f10 * p01 + f11 * p11 + f12 * p12 + f13 * p13
        m12 = f10 * p02 + f11 * p12 + f12 * p22 + f13 * p23
        m13 = f10 * p03 + f11 * p13 + f12 * p23 + f13 * p33
        m20 = f20 * p00 + f21 * p01 + f22 * p02 + f23 * p03
        m21 = f20 * p01 + f21 * p11 + f22 * p12 + f23 * p13
        m22 = f20 * p02 + f21 * p12 + f22 * p22 + f23 * p23
        m23 = f20 * p03 + f21 * p13 + f22 * p23 + f23 * p33
        m30 = f30 * p00 + f31 * p01 + f32 * p02 + f33 * p03
        m31 = f30 * p01 + f31 * p11 + f32 * p12 + f33 * p13
        m32 = f30 * p02 + f31 * p12 + f32 * p22 + f33 * p23
        m33 = f30 * p03 + f31 * p13 + f32 * p23 + f33 * p33
        # P = M F' + Q, upper triangle only.
        self.P = (
            m00 * f00 + m01 * f01 + m02 * f02 + m03 * f03 + Q[0],
            m00 * f10 + m01 * f11 + m02 * f12 + m03 * f13 + Q[1],
            m00 * f20 + m01 * f21 + m02 * f22 + m03 * f23 + Q[2],
            m00 * f30 + m01 * f31 + m02 * f32 + m03 * f33 + Q[3],
            m10 * f10 + m11 * f11 + m12 * f12 + m13 * f13 + Q[4],
            m10 * f20 + m11 * f21 + m12 * f22 + m13 * f23 + Q[5],
            m10 * f30 + m11 * f31 + m12 * f32 + m13 * f33 + Q[6],
            m20 * f20 + m21 * f21 + m22 * f22 + m23 * f23 + Q[7],
            m20 * f30 + m21 * f31 + m22 * f32 + m23 * f33 + Q[8],
            m30 * f30 + m31 * f31 + m32 * f32 + m33 * f33 + Q[9],
        )

    def update(self, h: Vec4, z: float, r: float, hold: int = -1) -> None:
        """Scalar measurement z = h x + v, v ~ N(0, r). `hold` (0..3) names a state whose
        estimate and variance the update leaves as they were (a Schmidt, "consider",
        update: its gain is 0, its covariances with the others change as theirs do), for a
        state the measurement must not teach for now; -1 holds none."""
        h0, h1, h2, h3 = h
        x0, x1, x2, x3 = self.x
        p00, p01, p02, p03, p11, p12, p13, p22, p23, p33 = self.P
        ph0 = p00 * h0 + p01 * h1 + p02 * h2 + p03 * h3
        ph1 = p01 * h0 + p11 * h1 + p12 * h2 + p13 * h3
        ph2 = p02 * h0 + p12 * h1 + p22 * h2 + p23 * h3
        ph3 = p03 * h0 + p13 * h1 + p23 * h2 + p33 * h3
        s = h0 * ph0 + h1 * ph1 + h2 * ph2 + h3 * ph3 + r
        k0, k1, k2, k3 = ph0 / s, ph1 / s, ph2 / s, ph3 / s
        if hold >= 0:
            k0, k1, k2, k3 = (0.0 if i == hold else k for i, k in enumerate((k0, k1, k2, k3)))
        y = z - (h0 * x0 + h1 * x1 + h2 * x2 + h3 * x3)
        self.x = (x0 + k0 * y, x1 + k1 * y, x2 + k2 * y, x3 + k3 * y)
        # Joseph form, as in FloatKalmanFilter2.update; it holds for any gain, the held
        # state's zero included.
        c = s - r
        w0, w1, w2, w3 = ph0 - k0 * c, ph1 - k1 * c, ph2 - k2 * c, ph3 - k3 * c
        self.P = (
            p00 - k0 * ph0 - w0 * k0 + r * k0 * k0,
            p01 - k0 * ph1 - w0 * k1 + r * k0 * k1,
            p02 - k0 * ph2 - w0 * k2 + r * k0 * k2,
            p03 - k0 * ph3 - w0 * k3 + r * k0 * k3,
            p11 - k1 * ph1 - w1 * k1 + r * k1 * k1,
            p12 - k1 * ph2 - w1 * k2 + r * k1 * k2,
            p13 - k1 * ph3 - w1 * k3 + r * k1 * k3,
            p22 - k2 * ph2 - w2 * k2 + r * k2 * k2,
            p23 - k2 * ph3 - w2 * k3 + r * k2 * k3,
            p33 - k3 * ph3 - w3 * k3 + r * k3 * k3,
        )


DT_BIN = 1e-3
"""Relative width of the step-size bins that share one discretisation (0.1 %)."""
_LOG_BIN = math.log1p(DT_BIN)


def dt_bin(dt: float) -> int:
    """The bin of a step of `dt` s (> 0): steps within about 0.1 % of each other share it.

    A live loop's dt wobbles (float rounding of monotonic deadlines, a caller's measured
    time): keyed on the exact float, or even on whole nanoseconds, each step of +-1 us
    jitter missed the cache and redid scipy's expm, several times a cached step's cost.
    """
    return round(math.log(dt) / _LOG_BIN)


class StepSizeCache(Generic[T]):
    """Discretisations per step-size bin (`dt_bin`), made for the first dt of each bin.

    Steps in one bin share the discretisation made for the first of them: an error of
    at most 0.1 % in the step length, far below the models' own. A replay's constant dt
    gives exactly the numbers of its own dt.
    """

    __slots__ = ("_entries", "_last", "_last_dt", "_limit", "_make")

    def __init__(self, make: Callable[[float], T], limit: int = 64) -> None:
        self._make = make
        self._entries: dict[int, T] = {}
        self._limit = limit  # bounds memory if dt keeps changing (a jittery log)
        self._last_dt = -1.0
        self._last: T | None = None

    def __len__(self) -> int:
        """The discretisations held."""
        return len(self._entries)

    def get(self, dt: float) -> T:
        """The discretisation for a step of `dt` s (made on first use of its bin)."""
        if dt == self._last_dt:
            return self._last  # type: ignore[return-value]
        key = dt_bin(dt)
        hit = self._entries.get(key)
        if hit is None:
            if len(self._entries) >= self._limit:
                self._entries.clear()
            hit = self._entries[key] = self._make(dt)
        self._last_dt, self._last = dt, hit
        return hit
