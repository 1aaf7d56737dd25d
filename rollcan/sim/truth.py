"""The true states of a run in ISO 8855 axes and SI units, and the truth CSV.

Axes: x forward, y left, z up; a left turn has delta_f, r, a_y and phi all > 0, and
phi > 0 is right side down. CommonRoad's model axes are SAE (y right, z down), so the
lateral quantities change sign here and roll does not (it is + right side down in both).

Definitions (columns of SCENARIO.truth.csv, one row per 10 ms, t on the CAN log's clock):
  t        s, time since the start of the recorded part (after settling)
  delta_f  rad, road-wheel angle of the front wheels
  vx       m/s, forward velocity (CommonRoad state 4, the whole vehicle)
  vy       m/s, lateral velocity of the sprung-mass CG in the yaw-aligned horizontal frame
           (CommonRoad state 11; it is the CG's own velocity, so it includes the CG's
           sideways sway as the body rolls about the ground-level roll axis)
  r        rad/s, yaw rate
  ay       m/s^2, true horizontal lateral acceleration of that point: dvy/dt + r vx
  phi, p   rad, rad/s, sprung-mass roll angle and rate
  ay_m     m/s^2, noise-free body-fixed accelerometer at the sprung-mass CG: specific force
           along the body y axis, ay cos(phi) + (g + az) sin(phi), az the CG's vertical
           (heave) acceleration, up. Because vy is the CG's own velocity, ay already holds
           the sprung mass's roll-acceleration contribution (the -h_s dp/dt of the paper);
           pitch is neglected (it changes body y only to second order).
  fz_fl, fz_fr, fz_rl, fz_rr  N, tyre normal forces (unclamped model values; < 0 = lifted)
  wheel_lift 1 if any tyre is under 50 N, else 0
  bank     rad, the road's cross slope at the car (+ right side down, the sign of roll)
  grade    rad, the road's grade (+ uphill)
  phi_abs  rad, the body's roll relative to gravity, phi + bank (phi, the roll the
           suspension and the tyre loads follow, is relative to the road)
On a tilted road (rollcan.sim.road) every velocity and acceleration is in the road's
plane, and the accelerometers measure specific force, gravity included: the lateral one
(a_y + g_y) cos(phi) + (g_n + az) sin(phi), with g_y the in-plane gravity across the car
(g sin(bank) to the right on a bank) and g_n its component along the road's normal.
The extra columns ax, ax_m, theta, omega_* are in `Truth` (500 Hz) for the sensor model.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rollcan.files import write_atomic
from rollcan.sim import plant as P
from rollcan.sim.run import DT, LIFT_OFF_FORCE, Trajectory

G = P.G

TRUTH_COLUMNS = (
    "t", "delta_f", "vx", "vy", "r", "ay", "phi", "p", "ay_m",
    "fz_fl", "fz_fr", "fz_rl", "fz_rr", "wheel_lift", "bank", "grade", "phi_abs",
)  # fmt: skip
"""Columns of the truth CSV, in order."""

TRUTH_PERIOD = 0.01
"""Truth CSV row spacing, s (100 Hz)."""


@dataclass
class Truth:
    """True states at every recorded step (500 Hz, DT), ISO axes, SI units (module docs).

    ax: m/s^2, dvx/dt - r vy. ax_m: body-fixed longitudinal specific force,
    ax cos(theta) - (g + az) sin(theta). theta: rad, pitch, + nose down (ISO).
    omega: (n, 4) wheel circumferential speeds R_w omega, m/s, FL FR RL RR.
    bank, grade: rad (module docs); bank_rate: rad/s, the road frame's roll rate at the car
    (the roll gyro reads p + bank_rate); phi_abs: rad, phi + bank.
    """

    t: np.ndarray
    delta_f: np.ndarray
    vx: np.ndarray
    vy: np.ndarray
    r: np.ndarray
    ay: np.ndarray
    phi: np.ndarray
    p: np.ndarray
    ay_m: np.ndarray
    fz: np.ndarray
    wheel_lift: np.ndarray
    ax: np.ndarray
    ax_m: np.ndarray
    theta: np.ndarray
    wheel_speed: np.ndarray
    bank: np.ndarray
    bank_rate: np.ndarray
    grade: np.ndarray
    phi_abs: np.ndarray

    def column(self, name: str) -> np.ndarray:
        """A truth CSV column by name (fz_* and wheel_lift included)."""
        wheels = {"fz_fl": 0, "fz_fr": 1, "fz_rl": 2, "fz_rr": 3}
        if name in wheels:
            return self.fz[:, wheels[name]]
        if name == "wheel_lift":
            return self.wheel_lift.astype(float)
        return getattr(self, name)


def truth_from_trajectory(traj: Trajectory, wheel_radius: float) -> Truth:
    """Map a run from CommonRoad's SAE axes to ISO and derive the accelerations."""
    x, dx = traj.x, traj.dx
    vx = x[:, P.VX]
    vy_sae, r_sae = x[:, P.VY], x[:, P.YAW_RATE]
    ay_sae = dx[:, P.VY] + r_sae * vx  # the library's dvy/dt is sumY_s/m_s - r vx
    ax = dx[:, P.VX] - r_sae * vy_sae
    phi = x[:, P.ROLL]
    theta_sae = x[:, P.PITCH]  # + nose up
    az_up = -dx[:, P.VZ]  # CommonRoad z is down
    ay = -ay_sae
    n = len(traj.t)
    gravity = traj.gravity if traj.gravity is not None else np.tile((0.0, 0.0, G), (n, 1))
    road = traj.road if traj.road is not None else np.zeros((n, 5))
    gx, gy_right, gn = gravity[:, 0], gravity[:, 1], gravity[:, 2]
    # specific force = acceleration - gravity; ISO y is left, the model's gy is to the right
    ay_m = (ay + gy_right) * np.cos(phi) + (gn + az_up) * np.sin(phi)
    # body x (nose up theta) has a +sin(theta) component along "up": reads +(g+az) sin(theta)
    ax_m = (ax - gx) * np.cos(theta_sae) + (gn + az_up) * np.sin(theta_sae)
    bank = road[:, 1]
    return Truth(
        t=traj.t,
        delta_f=-traj.steer,
        vx=vx,
        vy=-vy_sae,
        r=-r_sae,
        ay=ay,
        phi=phi,
        p=x[:, P.ROLL_RATE],
        ay_m=ay_m,
        fz=traj.fz,
        wheel_lift=traj.fz.min(axis=1) < LIFT_OFF_FORCE,
        ax=ax,
        ax_m=ax_m,
        theta=-theta_sae,
        # SAE wheel order LF RF LR RR is also FL FR RL RR: the labels name physical sides
        wheel_speed=wheel_radius * x[:, P.OMEGA],
        bank=bank,
        bank_rate=road[:, 2],
        grade=road[:, 3],
        phi_abs=phi + bank,
    )


def write_truth_csv(path: Path, truth: Truth) -> None:
    """Write the 100 Hz truth CSV (every TRUTH_PERIOD / DT-th step)."""
    step = round(TRUTH_PERIOD / DT)
    cols = [truth.column(name)[::step] for name in TRUTH_COLUMNS]
    with io.StringIO(newline="") as fh:
        writer = csv.writer(fh, lineterminator="\n")
        writer.writerow(TRUTH_COLUMNS)
        lift = TRUTH_COLUMNS.index("wheel_lift")
        for row in zip(*cols, strict=True):
            writer.writerow(
                [
                    f"{row[0]:.3f}",
                    *(f"{v:.6g}" for v in row[1:lift]),
                    str(int(row[lift])),
                    *(f"{v:.6g}" for v in row[lift + 1 :]),
                ]
            )
        write_atomic(path, fh.getvalue())


LEVEL_ROAD_COLUMNS = ("bank", "grade")
"""Columns a truth CSV written before roads tilted lacks: zero there (phi_abs is phi)."""


def read_truth_csv(path: Path) -> dict[str, np.ndarray]:
    """The truth CSV as arrays by column name (a level road's bank, grade and phi_abs
    filled in for a CSV of a version without them)."""
    data = np.genfromtxt(path, delimiter=",", names=True)
    names = data.dtype.names or ()
    out = {name: np.asarray(data[name], dtype=float) for name in TRUTH_COLUMNS if name in names}
    for name in LEVEL_ROAD_COLUMNS:
        out.setdefault(name, np.zeros_like(out["t"]))
    out.setdefault("phi_abs", out["phi"] + out["bank"])
    return out
