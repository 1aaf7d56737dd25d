"""What the vehicle's own models say an input should read, from the other inputs.

- `yaw_from_steering`: the linear single-track (bicycle) model, states v_y m/s and r
  rad/s, driven by the road-wheel angle delta rad at speed v_x m/s (below `KINEMATIC`
  m/s the no-slip geometry r = v_x delta / L); `steady_yaw_gain`: its steady state
  r / delta = v_x / (L + K_us v_x^2), 1/s.
- `roll_rate_from_ay`: the 1-DOF roll model, eq. (6), driven by a_y,m m/s^2: its roll
  rate, rad/s.
- `with_understeer`: the vehicle with another understeer gradient K_us (its front
  cornering stiffness changed, the rear's kept): a data sheet's tyres leave K_us open
  (the three simulated cars' files give 0; the cars understeer by 0.0002-0.0008
  rad/(m/s^2)), and `rollcan.offline.commission.steering` measures it where it can.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from rollcan.vehicle import VehicleParams

KINEMATIC = 3.0
"""m/s: below it the single-track model's slip is undefined; the geometry is used."""
SUBSTEPS = 4


def steady_yaw_gain(vehicle: VehicleParams, vx: np.ndarray) -> np.ndarray:
    """Steady-state yaw rate per road-wheel angle, 1/s, at speeds vx m/s."""
    k = vehicle.understeer_gradient()
    return vx / (vehicle.wheelbase + k * vx * vx)


def with_understeer(vehicle: VehicleParams, k_us: float) -> VehicleParams | None:
    """`vehicle` with understeer gradient `k_us` rad/(m/s^2) by its front axle's cornering
    stiffness (K_us = (m / L) (b / C_f - a / C_r)); None if no positive C_f gives it."""
    inverse = k_us * vehicle.wheelbase / vehicle.mass + vehicle.a / vehicle.C_r
    if not np.isfinite(inverse) or inverse <= 0:
        return None
    return dataclasses.replace(vehicle, C_f=vehicle.b / inverse)


def yaw_from_steering(
    vehicle: VehicleParams, delta: np.ndarray, vx: np.ndarray, dt: float
) -> np.ndarray:
    """The single-track model's yaw rate, rad/s, for delta rad and vx m/s every dt s (NaN
    inputs hold the model where it was)."""
    m, iz = vehicle.mass, vehicle.I_z
    a, b, cf, cr = vehicle.a, vehicle.b, vehicle.C_f, vehicle.C_r
    L = vehicle.wheelbase
    h = dt / SUBSTEPS
    vy = r = 0.0
    out = np.empty(delta.size)
    for i in range(delta.size):
        d, v = float(delta[i]), float(vx[i])
        if not (np.isfinite(d) and np.isfinite(v)):
            out[i] = r
            continue
        if abs(v) < KINEMATIC:
            r = v * d / L
            vy = b * r
            out[i] = r
            continue
        for _ in range(SUBSTEPS):
            fyf = cf * (d - (vy + a * r) / v)
            fyr = -cr * (vy - b * r) / v
            vy += h * ((fyf + fyr) / m - v * r)
            r += h * (a * fyf - b * fyr) / iz
        out[i] = r
    return out


def roll_rate_from_ay(vehicle: VehicleParams, ay: np.ndarray, dt: float) -> np.ndarray:
    """The 1-DOF roll model's roll rate, rad/s, for a_y,m m/s^2 every dt s."""
    c = vehicle.roll_coefficients()
    h = dt / SUBSTEPS
    phi = p = 0.0
    out = np.empty(ay.size)
    for i in range(ay.size):
        u = float(ay[i]) if np.isfinite(ay[i]) else 0.0
        for _ in range(SUBSTEPS):
            p += h * c.roll_accel(u, phi, p)
            phi += h * p
        out[i] = p
    return out
