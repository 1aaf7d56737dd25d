"""The wheel speeds against each other: sign, unit or scale of one wheel; front and rear.

- Each wheel against the median of the four while moving straight on: a ratio of -1, a
  unit ratio or any other scale beyond `SCALE_TOLERANCE` is that wheel's mapping.
- Front against rear: under traction (a_x,m > `TRACTION` m/s^2) the driven axle's wheels
  slip forward, so (driven - other) / v_x grows with a_x,m; a negative slope says the
  front and rear pairs are swapped. An all-wheel-drive car cannot tell.
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from rollcan.offline.commission.findings import Correction, Finding, Status, confidence
from rollcan.offline.commission.fits import fit
from rollcan.offline.commission.grid import WHEELS, Grid
from rollcan.offline.commission.relations import moving, speed
from rollcan.offline.commission.solve import UNIT_RATIOS, UNITS_OF, inverse_name
from rollcan.vehicle import DrivenAxle, VehicleParams

SCALE_TOLERANCE = 0.03
"""A wheel more than 3 % off the others' median while driving straight is mis-scaled."""
TRACTION = 0.3
MIN_SECONDS = 5.0
TURN_LIMIT = 0.045
"""|L r / v| below which a turn's geometry (the front axle on the larger circle) adds
less than 0.1 % to the traction slip the front/rear check measures."""


def _describe_ratio(ratio: float) -> tuple[float, str]:
    """(mapped / true, exact where it is a sign or unit error; description) of a wheel
    `ratio` times the others."""
    sign = math.copysign(1.0, ratio)
    for name in UNITS_OF["v"]:
        k = UNIT_RATIOS[name]
        for value, what in ((k, name), (1.0 / k, inverse_name(name))):
            if abs(math.log(abs(ratio) / value)) < 0.1:
                return sign * value, what if ratio > 0 else f"sign flipped and {what}"
    if ratio < 0 and abs(math.log(-ratio)) < SCALE_TOLERANCE:
        return -1.0, "sign flipped"
    return ratio, f"scale {ratio:.4g} times the others"


def each_wheel(grid: Grid) -> list[Finding]:
    """Every wheel against the median of the four."""
    if not all(w in grid.smooth for w in WHEELS):
        missing = [w for w in WHEELS if w not in grid.smooth]
        return [
            Finding(
                "wheels.each",
                tuple(missing),
                Status.MISSING,
                "wheel speeds not mapped or without a usable value: " + ", ".join(missing),
            )
        ]
    cols = np.vstack([grid.smooth[w] for w in WHEELS])
    with warnings.catch_warnings():  # a step with no usable wheel is NaN
        warnings.simplefilter("ignore", RuntimeWarning)
        med = np.nanmedian(np.abs(cols), axis=0)
    mov = moving(grid, med, physical=False)
    out = []
    for i, w in enumerate(WHEELS):
        sel = mov & grid.usable[w] & np.isfinite(cols[i])
        seconds = float(np.count_nonzero(sel)) * 0.01
        if seconds < MIN_SECONDS:
            out.append(
                Finding(
                    f"{w}.scale",
                    (w,),
                    Status.NO_EXCITATION,
                    f"{w}: under {MIN_SECONDS:g} s of driving: cannot compare it",
                    {"seconds": seconds},
                )
            )
            continue
        ratio = float(np.median(cols[i][sel] / med[sel]))
        spread = float(np.std(cols[i][sel] / med[sel]))
        ev = {
            "ratio_to_median": ratio,
            "ratio_spread": spread,
            "seconds": seconds,
            "share": seconds / (grid.n * 0.01),
        }
        if abs(np.log(abs(ratio))) <= SCALE_TOLERANCE and ratio > 0:
            out.append(
                Finding(
                    f"{w}.scale",
                    (w,),
                    Status.OK,
                    f"{w}: {ratio:.4f} times the median of the four",
                    ev,
                    "high",
                )
            )
            continue
        k, what = _describe_ratio(ratio)
        out.append(
            Finding(
                f"{w}.scale",
                (w,),
                Status.PROBLEM,
                f"{w}: {what} (median ratio {ratio:.4g} to the four wheels' median over "
                f"{seconds:.0f} s)",
                ev,
                "high",
                (Correction(w, factor=1.0 / k, why=f"{what}: {ratio:.4g} x the other wheels"),),
            )
        )
    return out


def front_rear(grid: Grid, vehicle: VehicleParams, ax_sign: float | None) -> Finding:
    """The driven axle's traction slip against a_x,m (see the module docstring);
    `ax_sign`: a_x,m's sign as the wheels' speed change says (None: it does not, and
    traction cannot be told from braking)."""
    names = (*WHEELS, "ax_m")
    if not all(n in grid.smooth for n in names):
        return Finding(
            "wheels.front_rear",
            WHEELS,
            Status.MISSING,
            "front/rear: needs all four wheel speeds and a_x,m",
        )
    if vehicle.driven_axle is DrivenAxle.ALL:
        return Finding(
            "wheels.front_rear",
            WHEELS,
            Status.NO_EXCITATION,
            "front/rear: an all-wheel-drive car's axles slip alike: cannot tell",
        )
    if ax_sign is None:
        return Finding(
            "wheels.front_rear",
            WHEELS,
            Status.NO_EXCITATION,
            "front/rear: a_x,m not verified against the wheels' speed change: cannot tell "
            "traction from braking",
        )
    s = grid.smooth
    ax = ax_sign * s["ax_m"]
    v = speed(grid)
    front = (s["wheel_fl"] + s["wheel_fr"]) / 2
    rear = (s["wheel_rl"] + s["wheel_rr"]) / 2
    driven, other = (front, rear) if vehicle.driven_axle is DrivenAxle.FRONT else (rear, front)
    with np.errstate(invalid="ignore", divide="ignore"):
        y = (driven - other) / v
        mask = moving(grid, v, False) & (ax > TRACTION) & grid.both(*names)
        if "yaw_rate" in s:
            # In a turn the front axle runs on the larger circle, faster than the rear by
            # sqrt(1 + (L r / v)^2) - 1 (11 % at full lock at 2 m/s), which a pull-away in
            # a turn reads as slip: only where that is below 0.1 % of the speed.
            mask &= np.abs(vehicle.wheelbase * s["yaw_rate"] / v) < TURN_LIMIT
    f = fit(y, [ax, np.ones(grid.n)], mask, grid.n)
    if f is None or f.seconds < MIN_SECONDS:
        return Finding(
            "wheels.front_rear",
            WHEELS,
            Status.NO_EXCITATION,
            f"front/rear: under {MIN_SECONDS:g} s of acceleration above "
            f"{TRACTION} m/s^2: not enough excitation",
            {"seconds": f.seconds if f else 0.0},
        )
    slope, se = f.coef[0], f.se[0]
    ev = f.evidence(("slip_per_ax", "slip_at_zero"))
    t_stat = slope / se if se > 0 else 0.0
    conf = confidence(t_stat, f.seconds)
    axle = str(vehicle.driven_axle)
    if abs(t_stat) < 4:
        return Finding(
            "wheels.front_rear",
            WHEELS,
            Status.NO_EXCITATION,
            f"front/rear: the {axle} (driven) wheels' slip under traction is not "
            f"measurable ({slope:.3g} +- {se:.2g} per m/s^2): not enough excitation",
            ev,
            conf,
        )
    if slope > 0:
        return Finding(
            "wheels.front_rear",
            WHEELS,
            Status.OK,
            f"front/rear: the {axle} (driven) wheels slip under traction "
            f"({slope:.3g} +- {se:.2g} per m/s^2 over {f.seconds:.0f} s)",
            ev,
            conf,
        )
    why = (
        f"front and rear swapped: the {axle} (driven) wheels run slower under traction "
        f"({slope:.3g} +- {se:.2g} per m/s^2 of a_x,m over {f.seconds:.0f} s)"
    )
    pairs = (("wheel_fl", "wheel_rl"), ("wheel_fr", "wheel_rr"))
    fixes = tuple(
        Correction(a, signal_of=b, why=why) for x, y2 in pairs for a, b in ((x, y2), (y2, x))
    )
    return Finding("wheels.front_rear", WHEELS, Status.PROBLEM, why, ev, conf, fixes)
