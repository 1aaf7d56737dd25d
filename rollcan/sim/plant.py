"""The plant: CommonRoad's multi-body model (`vehicle_dynamics_mb`, 29 states) with the fixes
of `rollcan.sim.traps`, driven by a road-wheel angle and a longitudinal acceleration.

CommonRoad's own axes are SAE (checked by simulation, pinned by a test): x forward, **y
right, z down**; a positive steering angle turns right, the left wheels are then outside
(faster, loaded) and the body rolls left side down, i.e. a *negative* roll angle. Roll is
positive right side down in SAE and in ISO 8855 alike, so only the lateral quantities
(steer, lateral velocity, yaw rate, lateral acceleration) change sign; the ISO mapping
lives in `rollcan.sim.truth`. Inputs to this module are in the model's axes.

Tilted roads (`Tilt`): the library's ground is a level plane, its gravity g along its z.
On a road with bank and grade the model's frame is the road's: the plane under the car,
z its normal. Gravity then has components in that plane, and `Plant.derivatives` adds them
where the library has g: the in-plane components to every body's translational equation
(the whole car's dv_x/dt, the sprung and both unsprung masses' dv_y/dt), the normal
component in place of g in their vertical equations (the suspension's preloads stay those
of the level car: the springs do not change with the road). Gravity acts at each body's
CG, and the library writes the roll and pitch equations about the CGs, so it adds no
moment there. The road frame turns with the bank's and the grade's change along the path:
each body's roll (and the body's pitch) is relative to the road, so the frame's angular
acceleration is subtracted from their angular accelerations (the translational terms of
that rotation, estimated at a few hundredths of a m/s^2 on these roads, are left out).
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from vehiclemodels.init_mb import init_mb
from vehiclemodels.parameters_vehicle1 import parameters_vehicle1
from vehiclemodels.parameters_vehicle2 import parameters_vehicle2
from vehiclemodels.parameters_vehicle3 import parameters_vehicle3

from rollcan.sim import traps

VEHICLES = {1: parameters_vehicle1, 2: parameters_vehicle2, 3: parameters_vehicle3}
"""CommonRoad parameter sets: 1 Ford Escort, 2 BMW 320i, 3 VW Vanagon."""

VEHICLE_NAMES = {1: "Ford Escort", 2: "BMW 320i", 3: "VW Vanagon"}

G = 9.81
"""Gravity, m/s^2, as the library uses it."""

# Indices into CommonRoad's 29-element state (0-based; the library's comments count from 1).
STEER, VX, YAW, YAW_RATE, ROLL, ROLL_RATE, PITCH, PITCH_RATE, VY, Z, VZ = (
    2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12,
)  # fmt: skip
ROLL_F, ROLL_RATE_F, VY_F, Z_F, VZ_F = 13, 14, 15, 16, 17
ROLL_R, ROLL_RATE_R, VY_R, Z_R, VZ_R = 18, 19, 20, 21, 22
OMEGA = slice(23, 27)  # wheel spin rates LF, RF, LR, RR, rad/s


ROOF_HEIGHT = {1: 1.40, 2: 1.38, 3: 1.95}
"""m, each vehicle's roof above the ground (CommonRoad has none: the cars' published
heights, Ford Escort Mk V, BMW 320i E30, VW Vanagon T3)."""


@dataclass(frozen=True, slots=True)
class Load:
    """An extra mass on the sprung body: `mass` kg with its CG `height` m above the
    ground, over the sprung mass's own CG in plan view (a roof box, a rack of tools)."""

    mass: float
    height: float

    @classmethod
    def on_roof(cls, vehicle: int, mass: float, above: float) -> Load:
        """`mass` kg `above` m over the roof of CommonRoad vehicle `vehicle`."""
        return cls(mass, ROOF_HEIGHT[vehicle] + above)


def add_load(p: Any, load: Load) -> Any:
    """A copy of parameters `p` with `load` on the sprung mass: its mass, CG height and roll
    and pitch inertias about the new CG (parallel axes), and the whole car's mass and CG
    height. The load sits over the sprung CG, so a, b and I_z are kept."""
    if not (load.mass >= 0 and load.height >= 0):
        raise ValueError(f"load {load}: mass and height must be >= 0")
    q = copy.deepcopy(p)
    m_s = p.m_s + load.mass
    h_s = (p.m_s * p.h_s + load.mass * load.height) / m_s
    shift = p.m_s * (p.h_s - h_s) ** 2 + load.mass * (load.height - h_s) ** 2
    q.m_s, q.h_s = m_s, h_s
    q.I_Phi_s, q.I_y_s = p.I_Phi_s + shift, p.I_y_s + shift
    q.m = p.m + load.mass
    q.h_cg = (p.m * p.h_cg + load.mass * load.height) / q.m
    return q


@dataclass(frozen=True, slots=True)
class Tilt:
    """Gravity in the plant's road frame at the car, model (SAE) axes of the yaw frame:
    gx forward, gy right, gz down (m/s^2), and the road frame's roll and pitch
    accelerations (rad/s^2, + right side down, + nose up)."""

    gx: float
    gy: float
    gz: float
    roll_accel: float = 0.0
    pitch_accel: float = 0.0


LEVEL = Tilt(0.0, 0.0, G)
"""A level road."""


def road_gravity(
    bank: float, grade: float, heading: float, roll_accel: float = 0.0, pitch_accel: float = 0.0
) -> Tilt:
    """Gravity on a road of `bank` (rad, + right side down) and `grade` (rad, + uphill) for
    a car whose yaw is `heading` rad (ISO, + left) from the road's direction.

    In the road's frame (along, across to the left, normal up) gravity is
    g (-sin grade, -cos grade sin bank, -cos grade cos bank); turned into the car's yaw
    frame and into the model's SAE axes (y right, z down)."""
    along = -G * math.sin(grade)
    left = -G * math.cos(grade) * math.sin(bank)
    c, s = math.cos(heading), math.sin(heading)
    gx = c * along + s * left
    gy_left = -s * along + c * left
    return Tilt(
        gx=gx,
        gy=-gy_left,
        gz=G * math.cos(grade) * math.cos(bank),
        roll_accel=roll_accel * c,
        pitch_accel=pitch_accel * c,
    )


@dataclass(frozen=True, slots=True)
class PlantConfig:
    """Which vehicle and which trap fixes (see `rollcan.sim.traps`).

    vehicle: CommonRoad parameter set 1, 2 or 3. load: extra mass on the body (None: none).
    friction_scale: tyre peak friction factor.
    steering_rate_limit: road-wheel rate limit, rad/s, replacing the library's 0.4.
    """

    vehicle: int = 3
    load: Load | None = None
    friction_scale: float = 1.0
    steering_rate_limit: float = 10.0
    continuous_camber: bool = True
    clamp_fz: bool = True
    resistance: traps.Resistance = field(default_factory=traps.Resistance)

    def __post_init__(self) -> None:
        if self.vehicle not in VEHICLES:
            raise ValueError(f"vehicle {self.vehicle}: must be one of {sorted(VEHICLES)}")


class Plant:
    """Right-hand side of the fixed multi-body model, in CommonRoad's (SAE) axes."""

    def __init__(self, config: PlantConfig | None = None) -> None:
        self.config = config or PlantConfig()
        p = VEHICLES[self.config.vehicle]()
        if self.config.load is not None:
            p = add_load(p, self.config.load)
        p = traps.raise_steering_rate_limit(p, self.config.steering_rate_limit)
        if self.config.friction_scale != 1.0:
            p = traps.scale_friction(p, self.config.friction_scale)
        self.p: Any = p
        self._dynamics = traps.patched_vehicle_dynamics_mb(
            clamp_fz=self.config.clamp_fz, continuous_camber=self.config.continuous_camber
        )

    def initial_state(self, vx: float) -> np.ndarray:
        """CommonRoad's `init_mb` state driving straight at `vx` m/s (not an equilibrium)."""
        return np.array(init_mb([0.0, 0.0, 0.0, vx, 0.0, 0.0, 0.0], self.p), dtype=float)

    def derivatives(
        self,
        x: np.ndarray,
        steer: float,
        steer_rate: float,
        accel: float,
        tilt: Tilt | None = None,
    ) -> np.ndarray:
        """dx/dt at state `x` with the road-wheel angle prescribed to `steer` rad (rate
        `steer_rate` rad/s) and the acceleration input `accel` m/s^2 (model axes), on a
        road whose gravity is `tilt` (None: level; module docs).

        The library is given a copy (it writes into its state argument, trap 5), and drag and
        rolling resistance are subtracted from dv_x/dt (trap 7).
        """
        xs = x.tolist()
        xs[STEER] = steer
        f = np.array(self._dynamics(xs, [steer_rate, accel], self.p))
        f[VX] -= self.config.resistance.deceleration(x[VX], self.p.m)
        if tilt is not None:
            f[VX] += tilt.gx
            f[[VY, VY_F, VY_R]] += tilt.gy
            f[[VZ, VZ_F, VZ_R]] += tilt.gz - G
            f[[ROLL_RATE, ROLL_RATE_F, ROLL_RATE_R]] -= tilt.roll_accel
            f[PITCH_RATE] -= tilt.pitch_accel
        return f

    def normal_forces(self, x: np.ndarray) -> np.ndarray:
        """Tyre normal forces LF, RF, LR, RR, N, as the library computes them (unclamped).

        Repeats four lines of `vehicle_dynamics_mb` (the library does not return them); a
        test checks they carry the vehicle's weight at rest.
        """
        p = self.p
        cf, sf = math.cos(x[ROLL_F]), math.sin(x[ROLL_F])
        cr, sr = math.cos(x[ROLL_R]), math.sin(x[ROLL_R])
        zf = x[Z_F] + p.R_w * (cf - 1)
        zr = x[Z_R] + p.R_w * (cr - 1)
        return p.K_zt * np.array(
            [
                zf - 0.5 * p.T_f * sf,
                zf + 0.5 * p.T_f * sf,
                zr - 0.5 * p.T_r * sr,
                zr + 0.5 * p.T_r * sr,
            ]
        )
