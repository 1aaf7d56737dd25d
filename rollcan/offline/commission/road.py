"""What a road's bank can put into the lateral relation, and what it cannot.

On a road banked by beta the lateral accelerometer reads gravity's pull across the road
as well as the car's acceleration: a_y,m = s v_x r + c(t), with c = g sin(beta) (and the
accelerometer's own bias). A 7 deg banked curve at 3.5 m/s^2 takes a third of a_y,m, and
a plain fit of a_y,m on v_x r reads 0.70 where the mapping is right. So the lateral
relation also asks whether some slope s explains the drive with a road term that a real
road can give:

- bounded: |c| <= `ROAD_LIMIT`, g sin(`MAX_BANK`), 1.37 m/s^2 (8 deg: a steep motorway
  ramp's superelevation with a cross slope on top); a flipped sign of a_y,m (or of the
  yaw rate) is an error of 2 v_x r, several m/s^2 in any curve, and a unit error one of
  a factor 3.6 or more: neither fits under the bound;
- slowly varying: c is the residual a_y,m - s v_x r averaged over `BANK_TIME` s (a bank
  ramps over tens of metres, seconds at road speeds), so whatever changes faster (the
  lateral dynamics of a lane change, and any mapping error in them) is left to explain.

`RoadAllowance.unexplained(s)` is what is left: the fast residual plus the slow part
beyond the bound, the sum of squares over the drive. A slope is *explained* where it
leaves at most `EXPLAINED` times what the best slope leaves (the residual energy of the
lateral dynamics is the yardstick, whatever the sensors' noise). A drive tells the
slope's sign only if no slope of the other sign is explained (the road alone cannot have
given its lateral acceleration), and tells it from a unit error only if the explained
slopes span less than `RoadAllowance.spread` allows (`relations.MAX_SPREAD`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize_scalar

from rollcan.offline.commission.grid import STEP, smooth
from rollcan.vehicle import G

MAX_BANK = math.radians(8.0)
"""rad: the steepest bank (with cross slope) a road may have under the drive."""
ROAD_LIMIT = G * math.sin(MAX_BANK)
"""m/s^2: the largest road term c the lateral relation allows."""
BANK_TIME = 2.0
"""s: the road term is the residual's moving average over this (a bank changes no faster)."""
EXPLAINED = 2.0
"""A slope is explained if it leaves at most this many times the best slope's residual."""
DECIMATE = 5
"""Grid steps per sample of the profile (0.05 s: the inputs are smoothed over 0.2 s)."""
_LOG_STEP = 0.02
_LOG_RANGE = (math.log(1e-3), math.log(1e3))
_WINDOW_POINTS = 31


def _slopes() -> np.ndarray:
    mags = np.exp(np.arange(_LOG_RANGE[0], _LOG_RANGE[1] + _LOG_STEP / 2, _LOG_STEP))
    return np.concatenate([-mags[::-1], [0.0], mags])


@dataclass(frozen=True)
class RoadAllowance:
    """y = s x + c(t) with the road term c bounded and slow (module docstring).

    The samples are y and x split into their moving averages over BANK_TIME (`my`,
    `mx`) and the rest (`hy`, `hx`), every DECIMATE-th usable step.
    """

    hy: np.ndarray
    hx: np.ndarray
    my: np.ndarray
    mx: np.ndarray
    best: float
    """The least unexplained residual over every slope."""
    best_slope: float
    lo: float
    """The explained slopes' hull: lo..hi (NaN if none is)."""
    hi: float
    one_sign: bool
    """The explained slopes all have one sign (and 0 is not among them)."""
    total: int = 0
    """The drive's grid steps (the samples' share of it: DECIMATE steps each)."""

    def unexplained(self, s: float | np.ndarray) -> np.ndarray:
        """Sum of squares left at slope(s) `s` (an array for an array)."""
        ss = np.atleast_1d(np.asarray(s, dtype=float))
        out = np.empty(ss.size)
        for i in range(0, ss.size, 128):  # 128 slopes at a time: a few MB of floats
            chunk = ss[i : i + 128, None]
            slow = self.my - chunk * self.mx
            u = self.hy - chunk * self.hx + slow - np.clip(slow, -ROAD_LIMIT, ROAD_LIMIT)
            out[i : i + 128] = np.einsum("ij,ij->i", u, u)
        return out

    def road_term(self, s: float) -> np.ndarray:
        """The road term c (m/s^2) at slope s, per sample."""
        return np.clip(self.my - s * self.mx, -ROAD_LIMIT, ROAD_LIMIT)

    def best_in(self, lo: float, hi: float) -> tuple[float, float]:
        """(slope, unexplained / best) of the slope in [lo, hi] (same sign) leaving the least."""
        if lo * hi <= 0:
            ss = np.linspace(lo, hi, _WINDOW_POINTS)
        else:
            ss = math.copysign(1.0, lo) * np.geomspace(abs(lo), abs(hi), _WINDOW_POINTS)
        u = self.unexplained(ss)
        i = int(np.argmin(u))
        return float(ss[i]), float(u[i] / self.best) if self.best > 0 else math.inf

    def explains(self, lo: float, hi: float) -> bool:
        """Whether some slope in [lo, hi] is explained."""
        return self.best_in(lo, hi)[1] <= EXPLAINED

    @property
    def spread(self) -> float:
        """The largest explained slope over the smallest, in size (inf if they do not have
        one sign)."""
        if not self.one_sign:
            return math.inf
        return max(abs(self.lo), abs(self.hi)) / min(abs(self.lo), abs(self.hi))

    def evidence(self, s: float) -> dict[str, float]:
        """The road term at slope s: its largest size as a bank (deg), the share of the
        drive where it is beyond 1 deg, and the explained slopes."""
        c = self.road_term(s)
        big = np.abs(c) > G * math.sin(math.radians(1.0))
        largest = float(np.max(np.abs(c)))
        return {
            "road_slope": s,
            "road_unexplained": float(self.unexplained(s)[0] / self.best),
            "road_bank_deg": math.degrees(math.asin(min(largest / G, 1.0))),
            "road_share_over_1deg": min(
                float(np.count_nonzero(big)) * DECIMATE / max(self.total, 1), 1.0
            ),
            "road_max_bank_deg": math.degrees(MAX_BANK),
            "explained_lo": self.lo,
            "explained_hi": self.hi,
            "best_slope": self.best_slope,
        }

    def describe(self, expected: float, lo: float, hi: float) -> tuple[str, dict[str, float]]:
        """In words and figures, how the road term explains the slopes lo..hi around
        `expected`: at `expected` itself if it is explained, else at the best of them."""
        s, ratio = self.best_in(lo, hi)
        if self.unexplained(expected)[0] <= EXPLAINED * self.best:
            s = expected
        ev = self.evidence(s)
        span = f"slopes {self.lo:.3g} to {self.hi:.3g} explain the drive"
        if ratio > EXPLAINED:
            return f"with a road bank of up to {math.degrees(MAX_BANK):g} deg, only {span}", ev
        return (
            f"with a road bank of up to {math.degrees(MAX_BANK):g} deg, {span}: {s:.3g} with "
            f"{ev['road_bank_deg']:.1f} deg at most, beyond 1 deg on "
            f"{100 * ev['road_share_over_1deg']:.0f} % of the drive",
            ev,
        )


def road_allowance(y: np.ndarray, x: np.ndarray, mask: np.ndarray) -> RoadAllowance | None:
    """The allowance of y = s x + c(t) over the grid steps of `mask` (of the drive's
    `mask.size`); None without enough."""
    ok = mask & np.isfinite(x) & np.isfinite(y)
    width = round(BANK_TIME / STEP)
    yy, xx = np.where(ok, y, 0.0), np.where(ok, x, 0.0)
    my, mx = smooth(yy, ok, width), smooth(xx, ok, width)
    ok &= np.isfinite(my) & np.isfinite(mx)
    idx = np.flatnonzero(ok)[::DECIMATE]
    if idx.size < 10:
        return None
    hy, hx = yy[idx] - my[idx], xx[idx] - mx[idx]
    road = RoadAllowance(hy, hx, my[idx], mx[idx], 0.0, 0.0, math.nan, math.nan, False)
    ss = _slopes()
    u = road.unexplained(ss)
    i = int(np.argmin(u))
    near = ss[max(i - 1, 0)], ss[min(i + 1, ss.size - 1)]
    refined = minimize_scalar(
        lambda s: float(road.unexplained(s)[0]), bounds=near, method="bounded"
    )
    best_slope, best = (
        (float(refined.x), float(refined.fun))
        if refined.fun < u[i]
        else (float(ss[i]), float(u[i]))
    )
    best = max(best, float(np.finfo(float).tiny))
    inside = np.append(ss[u <= EXPLAINED * best], best_slope)
    one_sign = bool(np.all(inside > 0) or np.all(inside < 0))
    return RoadAllowance(
        hy,
        hx,
        road.my,
        road.mx,
        best,
        best_slope,
        float(np.min(inside)),
        float(np.max(inside)),
        one_sign,
        mask.size,
    )
