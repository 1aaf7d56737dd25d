"""The 3-DOF yaw-roll linear model (docs/paper.md), x = [v_y, r, phi, p], input delta_f.

    lateral:  M (dv_y/dt + r v_x) - M_s h_s dp/dt = F_yf + F_yr
    yaw:      I_z dr/dt - I_xz dp/dt = a F_yf - b F_yr
    roll:     I_eq dp/dt - I_xz dr/dt - M_s h_s (dv_y/dt + r v_x)
                  = (M_s g h_s - k_phi) phi - c_phi p
    tyres:    F_yf = C_f (delta_f - (v_y + a r)/v_x + eps_f phi),
              F_yr = C_r (-(v_y - b r)/v_x + eps_r phi)
with M = M_s + M_u and I_eq = I_x + M_s h_s^2. Written as E dx/dt = F x + G delta_f and
solved for A = E^-1 F, B = E^-1 G. The model degenerates as v_x -> 0.
"""

from __future__ import annotations

import numpy as np

from rollcan.vehicle import G, VehicleParams


def _mass_matrix(v: VehicleParams) -> np.ndarray:
    """E of E dx/dt = F x + G u (module docs)."""
    msh = v.M_s * v.h_s
    return np.array(
        [
            [v.mass, 0.0, 0.0, -msh],
            [0.0, v.I_z, 0.0, -v.I_xz],
            [0.0, 0.0, 1.0, 0.0],
            [-msh, -v.I_xz, 0.0, v.I_eq],
        ]
    )


def yaw_roll_matrices(v: VehicleParams, vx: float) -> tuple[np.ndarray, np.ndarray]:
    """Continuous-time (A (4, 4), B (4, 1)) at forward speed `vx` m/s (vx must be > 0)."""
    if not vx > 0:
        raise ValueError(f"the 3-DOF model needs v_x > 0, got {vx}")
    M = v.mass
    msh = v.M_s * v.h_s
    E = _mass_matrix(v)
    cf, cr, a, b = v.C_f, v.C_r, v.a, v.b
    F = np.array(
        [
            [
                -(cf + cr) / vx,
                -(a * cf - b * cr) / vx - M * vx,
                cf * v.eps_f + cr * v.eps_r,
                0.0,
            ],
            [
                -(a * cf - b * cr) / vx,
                -(a * a * cf + b * b * cr) / vx,
                a * cf * v.eps_f - b * cr * v.eps_r,
                0.0,
            ],
            [0.0, 0.0, 0.0, 1.0],
            [0.0, msh * vx, msh * G - v.k_phi, -v.c_phi],
        ]
    )
    Gin = np.array([[cf], [a * cf], [0.0], [0.0]])
    Einv = np.linalg.inv(E)
    return Einv @ F, Einv @ Gin


def bank_input(v: VehicleParams, vx: float) -> np.ndarray:
    """dx/dt per unit sin(bank) (4,): gravity across a road banked by `bank` (+ right side
    down) pulls every mass to the right, M g sin(bank), and acts on the sprung mass at its
    CG, h_s above the roll axis, as a lateral acceleration would (M_s h_s g sin(bank))."""
    if not vx > 0:
        raise ValueError(f"the 3-DOF model needs v_x > 0, got {vx}")
    msh = v.M_s * v.h_s
    return np.linalg.solve(_mass_matrix(v), np.array([-v.mass * G, 0.0, 0.0, msh * G]))


def steady_state(v: VehicleParams, vx: float, delta_f: float) -> np.ndarray:
    """The model's equilibrium [v_y, r, phi, p] for a constant `delta_f` rad at `vx` m/s."""
    A, B = yaw_roll_matrices(v, vx)
    return -np.linalg.solve(A, B[:, 0] * delta_f)
