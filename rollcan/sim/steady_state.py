"""Steady-state cornering figures computed from CommonRoad parameters alone (no simulation).

They are the oracle of the plant's consistency test (tests/sim/test_steady_state.py).
Small angles, ISO axes, steady turn with lateral acceleration a_y (m/s^2).

Roll. The roll axis is at ground level (h_raf = h_rar = 0). Per axle i (f, r):
  suspension roll stiffness  k_si = K_si T_i^2 / 2 - K_tsi   (N m/rad; CommonRoad's K_ts
                             enters sumL with the opposite sign to the springs, and is < 0)
  tyre roll stiffness        k_ti = K_zt T_i^2 / 2 - W_i R_w  (W_i static axle load; the
                             second term: the contact patches move as the wheel rolls)
The sprung mass (M_s, CG h_s above the roll axis) and each unsprung mass (m_ui, centre at
R_w) balance, with phi the sprung roll and phi_i the axle roll:
  sum_i k_si (phi - phi_i) = M_s h_s (a_y + g phi)
  (k_ti + k_si) phi_i - k_si phi = m_ui R_w a_y
so the tyres' vertical compliance acts in series with the suspension. The lateral tyre
compliance (K_lt) and the heave-dependent lever arms are neglected (each < 1 %).

Understeer. CommonRoad's Magic Formula has B_y = p_ky1 / (p_cy1 p_dy1), independent of F_z,
and D_y proportional to F_z: each tyre's lateral force is F_z times a function of slip,
so lateral load transfer does not change an axle's force, and the axle cornering stiffness
is C_i = |p_ky1| W_i. The understeer gradient K_us = W_f / (g C_f) - W_r / (g C_r) is then
exactly 0 (neutral steer) up to second-order effects (camber, combined slip from the drive
force at the rear, steering geometry), and the steady road-wheel angle is L/R + K_us a_y.
"""

from __future__ import annotations

from typing import Any

import numpy as np

G = 9.81


def axle_loads(p: Any) -> tuple[float, float]:
    """Static front and rear axle loads, N (as CommonRoad's init_mb computes them)."""
    L = p.a + p.b
    return p.m_s * G * p.b / L + p.m_uf * G, p.m_s * G * p.a / L + p.m_ur * G


def roll_stiffnesses(p: Any) -> dict[str, float]:
    """Suspension (k_sf, k_sr) and tyre (k_tf, k_tr) roll stiffnesses, N m/rad."""
    W_f, W_r = axle_loads(p)
    return {
        "k_sf": p.K_sf * p.T_f**2 / 2 - p.K_tsf,
        "k_sr": p.K_sr * p.T_r**2 / 2 - p.K_tsr,
        "k_tf": p.K_zt * p.T_f**2 / 2 - W_f * p.R_w,
        "k_tr": p.K_zt * p.T_r**2 / 2 - W_r * p.R_w,
    }


def roll_gradient(p: Any) -> float:
    """Steady sprung-mass roll per lateral acceleration, rad/(m/s^2) (module docs)."""
    k = roll_stiffnesses(p)
    a = np.array(
        [
            [k["k_sf"] + k["k_sr"] - p.m_s * G * p.h_s, -k["k_sf"], -k["k_sr"]],
            [-k["k_sf"], k["k_tf"] + k["k_sf"], 0.0],
            [-k["k_sr"], 0.0, k["k_tr"] + k["k_sr"]],
        ]
    )
    b = np.array([p.m_s * p.h_s, p.m_uf * p.R_w, p.m_ur * p.R_w])
    return float(np.linalg.solve(a, b)[0])


def cornering_stiffnesses(p: Any) -> tuple[float, float]:
    """Front and rear axle cornering stiffness, N/rad, C_i = |p_ky1| W_i."""
    W_f, W_r = axle_loads(p)
    return abs(p.tire.p_ky1) * W_f, abs(p.tire.p_ky1) * W_r


def understeer_gradient(p: Any) -> float:
    """K_us = W_f / (g C_f) - W_r / (g C_r), rad/(m/s^2)."""
    W_f, W_r = axle_loads(p)
    C_f, C_r = cornering_stiffnesses(p)
    return W_f / (G * C_f) - W_r / (G * C_r)


def steer_for(p: Any, v: float, ay: float) -> float:
    """Steady road-wheel angle, rad, for `ay` m/s^2 at `v` m/s: L ay / v^2 + K_us ay."""
    return (p.a + p.b) * ay / v**2 + understeer_gradient(p) * ay
