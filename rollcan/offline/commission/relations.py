"""The kinematic relations between inputs that hold on any drive, as fitted slopes.

Each relation is a regression y = slope * x + intercept whose slope is 1 for a correct
mapping and scales exactly with the inputs' mapping factors (all are linear): for factors
k (mapped = k * true) it reads the product `powers` of them.

  lat       a_y,m  on  v_x r                          k_ay / (k_v k_r)
  yaw_rear  r      on  (v_rr - v_rl) / track          k_r / k_v   (x -1 if left/right swapped)
  yaw_front r      on  (v_fr - v_fl) / track          k_r / k_v   (the same, front axle)
            (both over the half of the drive with the least |a_x,m|: `quiet`; fitted as
            the wheels' difference on r, whose slope's inverse is the relation's: the
            side with the noise and the slip is the regressand, or least squares would
            pull the slope towards zero)
  long      dv_x/dt on a_x,m, both high-passed        k_v / k_ax
  roll      p      on  the 1-DOF model's p from a_y,m k_p / k_ay

The lateral accelerometer reads a road's bank (g sin beta) as well as the car's
acceleration: `lat` also holds where a road term c(t), a bank of at most 8 deg that
changes over seconds, explains a_y,m at a slope within the tolerance
(`rollcan.offline.commission.road`), and judges only where no such term explains a slope
of the other sign or a unit error (`MAX_SPREAD`).

An accelerometer reads the road's grade (g sin theta) as well as the car's acceleration:
`long` also compares the two less their moving averages over `GRADE_WINDOW` s, which a
hill's grade changes too slowly to pass, and keeps whichever fit correlates better (a
drive whose speed changes slowly, on a level road, keeps the plain one).

The slopes of a correct mapping are not exactly 1 (the accelerometer reads the body's roll,
a pitching body reads gravity, the steered wheels' difference is not the rear's):
`TOLERANCE` is the log-ratio within which a slope is taken as 1.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

from rollcan.offline.commission import kinematics
from rollcan.offline.commission.fits import Fit, fit
from rollcan.offline.commission.grid import STEP, Grid, smooth
from rollcan.offline.commission.road import RoadAllowance, road_allowance
from rollcan.vehicle import DrivenAxle, G, VehicleParams

POWERS: dict[str, dict[str, int]] = {
    "lat": {"ay_m": 1, "v": -1, "yaw_rate": -1},
    "yaw_rear": {"yaw_rate": 1, "v": -1, "swap_rear": 1},
    "yaw_front": {"yaw_rate": 1, "v": -1, "swap_front": 1},
    "long": {"v": 1, "ax_m": -1},
    "roll": {"roll_rate": 1, "ay_m": -1},
}
TOLERANCE = {"lat": 0.3, "yaw_rear": 0.25, "yaw_front": 0.25, "long": 0.25, "roll": 0.5}
"""|ln(slope)| under which a relation holds (its correct-mapping spread with a margin):
of the wheels' difference, the un-driven axle's (`DRIVEN_TOLERANCE` for the driven one)."""
DRIVEN_TOLERANCE = 0.7
"""The driven axle's wheels slip apart under their drive torque even while a_x,m is small
(the simulated cars' read 0.9-1.35 of r * track): their difference says left from right,
not the scale. An all-wheel-drive car's axles both get half of it."""


MAX_SPREAD = G * math.exp(-2 * TOLERANCE["lat"])
"""The widest span (largest / smallest) of the slopes a road's bank lets the lateral
relation explain for it to judge: under it, a_y,m mapped in g for m/s^2 (a factor 9.81)
cannot be explained as a correct mapping on a banked road (both ends within the
tolerance), nor can its sign (the explained slopes have one sign)."""


def tolerance(name: str, vehicle: VehicleParams) -> float:
    """Relation `name`'s tolerance for `vehicle` (see TOLERANCE)."""
    driven = {DrivenAxle.FRONT: "yaw_front", DrivenAxle.REAR: "yaw_rear"}.get(vehicle.driven_axle)
    if name == driven:
        return DRIVEN_TOLERANCE
    if vehicle.driven_axle is DrivenAxle.ALL and name in ("yaw_front", "yaw_rear"):
        return DRIVEN_TOLERANCE / 2
    return TOLERANCE[name]


WHAT = {
    "lat": "a_y,m against v_x * r",
    "yaw_rear": "r against the rear wheels' speed difference / track",
    "yaw_front": "r against the front wheels' speed difference / track",
    "long": "dv_x/dt (wheels) against a_x,m",
    "roll": "p against the 1-DOF roll model's p from a_y,m",
}
MIN_CORR = 0.7
"""|correlation| a relation needs to say anything (a scale-free test of excitation)."""
MIN_SECONDS = 10.0
GRADE_WINDOW = 4.0
"""s: the high-pass of the `long` relation."""
MOVING = 3.0
"""m/s: the relations are fitted above this speed."""


def speed(grid: Grid) -> np.ndarray:
    """v_x, m/s: the mean of the usable wheel speeds (smoothed), NaN where none is."""
    cols = [
        grid.smooth[w] for w in ("wheel_fl", "wheel_fr", "wheel_rl", "wheel_rr") if w in grid.smooth
    ]
    if not cols:
        return np.full(grid.n, np.nan)
    if len(cols) == 1:
        return cols[0]
    with warnings.catch_warnings():  # a step with no usable wheel is NaN, as it should be
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.nanmean(np.vstack(cols), axis=0)


def high_pass(values: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """`values` less their centred moving average over GRADE_WINDOW s (of the steps in
    `mask` with a finite value)."""
    ok = mask & np.isfinite(values)
    return values - smooth(values, ok, round(GRADE_WINDOW / STEP))


def quiet(ax: np.ndarray | None, mask: np.ndarray) -> np.ndarray:
    """The steps of `mask` whose |a_x,m| is below its median there (scale-free): the
    wheels' speed difference is r * track only while they roll freely, and traction or
    braking slips them apart. All True without a_x,m."""
    if ax is None:
        return np.ones(mask.size, dtype=bool)
    ok = mask & np.isfinite(ax)
    if not ok.any():
        return ok
    with np.errstate(invalid="ignore"):
        return ok & (np.abs(ax) <= float(np.median(np.abs(ax[ok]))))


def _corr(rel: Relation) -> float:
    return rel.fit.corr if rel.fit is not None else 0.0


def moving(grid: Grid, v: np.ndarray, physical: bool) -> np.ndarray:
    """Steps the relations use: above `MOVING` m/s, or (not `physical`, the wheels' unit
    not yet known) above a fifth of the drive's 95th-percentile speed."""
    finite = np.isfinite(v)
    if not finite.any():
        return finite
    limit = MOVING if physical else 0.2 * float(np.percentile(np.abs(v[finite]), 95))
    with np.errstate(invalid="ignore"):
        return finite & (np.abs(v) > limit)


@dataclass(frozen=True)
class Relation:
    """One relation's fit, and whether the drive lets it say anything."""

    name: str
    fit: Fit | None
    tolerance: float
    inverse: bool = False
    """The fit is x on y: the relation's slope is the inverse of the fit's."""
    road: RoadAllowance | None = None
    """The lateral relation's: the slopes a road's bank explains (rollcan...road)."""

    @property
    def usable(self) -> bool:
        """A fit with a strong enough correlation over enough of the drive; with a road
        allowance, one whose explained slopes have one sign and span under MAX_SPREAD."""
        f = self.fit
        if f is None or abs(f.corr) < MIN_CORR or f.seconds < MIN_SECONDS:
            return False
        return self.road is None or self.road.spread < MAX_SPREAD

    @property
    def slope_se(self) -> float:
        """The slope's standard error (of the inverse: se / fit slope^2)."""
        f = self.fit
        if f is None or f.coef[0] == 0:
            return float("nan")
        return f.se[0] / f.coef[0] ** 2 if self.inverse else f.se[0]

    def line(self) -> tuple[float, float]:
        """(slope, intercept) of y on x as the module docstring writes the relation."""
        f = self.fit
        if f is None:
            return float("nan"), float("nan")
        if self.inverse:
            return self.slope, -f.coef[1] / f.coef[0] if f.coef[0] else float("nan")
        return f.coef[0], f.coef[1]

    @property
    def holds(self) -> bool:
        """The slope is positive and within its tolerance of 1 (`holds_for`)."""
        return self.holds_for(1.0)

    def holds_for(self, expected: float) -> bool:
        """The slope has the sign of `expected` and is within the tolerance of it (a log
        ratio); with a road allowance, some slope there is explained."""
        if self.road is not None:
            return self.road.explains(*self.window(expected))
        ratio = self.slope / expected
        return ratio > 0 and abs(math.log(ratio)) <= self.tolerance

    def window(self, expected: float) -> tuple[float, float]:
        """The slopes within the tolerance of `expected`, the smaller first."""
        a, b = expected * math.exp(-self.tolerance), expected * math.exp(self.tolerance)
        return min(a, b), max(a, b)

    @property
    def slope(self) -> float:
        """The relation's slope: the fit's, or its inverse (`inverse`); NaN if none."""
        f = self.fit
        if f is None or (self.inverse and f.coef[0] == 0):
            return float("nan")
        return 1.0 / f.coef[0] if self.inverse else f.coef[0]


def relations(grid: Grid, vehicle: VehicleParams, physical: bool) -> dict[str, Relation]:
    """Every relation the inputs allow (see the module docstring)."""
    s, one = grid.smooth, np.ones(grid.n)
    v = speed(grid)
    mov = moving(grid, v, physical)
    out: dict[str, Relation] = {}

    def put(
        name: str, needs: tuple[str, ...], y, xs, mask, inverse: bool = False, road=False
    ) -> None:
        if all(n in s for n in needs):
            steps = mask & grid.both(*needs)
            found = fit(y, xs, steps, grid.n)
            allowance = road_allowance(y, xs[0], steps) if road else None
            out[name] = Relation(name, found, tolerance(name, vehicle), inverse, allowance)

    wheels = ("wheel_fl", "wheel_fr", "wheel_rl", "wheel_rr")
    have_wheels = all(w in s for w in wheels)
    if have_wheels:
        vr = v * s.get("yaw_rate", one)
        put("lat", ("ay_m", "yaw_rate"), s.get("ay_m"), [vr, one], mov, road=True)
        track = vehicle.track
        rear = (s["wheel_rr"] - s["wheel_rl"]) / track
        front = (s["wheel_fr"] - s["wheel_fl"]) / track
        calm = mov & quiet(s.get("ax_m"), mov)
        r = s.get("yaw_rate", one)
        put("yaw_rear", ("yaw_rate", "wheel_rl", "wheel_rr"), rear, [r, one], calm, True)
        put("yaw_front", ("yaw_rate", "wheel_fl", "wheel_fr"), front, [r, one], calm, True)
        if "ax_m" in s:
            dv = np.gradient(v, STEP)
            put("long", ("ax_m",), dv, [s["ax_m"], one], mov)
            plain = out.get("long")
            put("long", ("ax_m",), high_pass(dv, mov), [high_pass(s["ax_m"], mov), one], mov)
            passed = out["long"]
            if plain is not None and abs(_corr(plain)) >= abs(_corr(passed)):
                out["long"] = plain
    if "roll_rate" in s and "ay_m" in s:
        model = kinematics.roll_rate_from_ay(vehicle, s["ay_m"], STEP)
        all_steps = np.ones(grid.n, dtype=bool)
        put("roll", ("roll_rate", "ay_m"), s["roll_rate"], [model, one], all_steps)
    return out
