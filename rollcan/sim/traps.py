"""The named fixes for known traps in CommonRoad's multi-body model (commonroad-vehicle-models).

Every fix composes with the library instead of editing it. The one place that changes a
library function's behaviour is `patched_vehicle_dynamics_mb`: it rebinds the *globals*
of a copy of `vehicle_dynamics_mb` so that its tyre calls go to the fixed tyre functions
below; the library module itself is left untouched. `LIBRARY_SOURCE_SHA256` pins the
source of every library function these fixes depend on, and a test fails if it changes.

The traps, and what is done about each:

1. `formula_lateral` adds ``sign(camber)`` offset terms (p_hy1, p_vy1) that jump at zero
   camber; straight driving then oscillates by itself. Fix: `continuous_formula_lateral`
   keeps only the camber-proportional terms (p_hy3, p_vy3).
2. Normal forces are not clamped: a lifting wheel gets F_z < 0 and reversed tyre forces.
   Fix: `clamped_tyre_model` feeds every tyre formula max(F_z, F_Z_MIN). The unsprung
   masses still feel the (negative) spring force, so the plant is not valid after lift-off:
   runs end shortly after it and say so (see `rollcan.sim.plant`).
3. The steering-rate limit (p.steering.v_max, 0.4 rad/s) silently slows fast steering.
   Fix: `raise_steering_rate_limit`; the plant also prescribes the road-wheel angle.
4. `init_mb` is not an equilibrium (it starts with zero suspension deflection). Fix: every
   run settles first (`rollcan.sim.plant.settle`) and records only after that.
5. The model divides by zero at zero wheel speed and writes into its state argument.
   Fix: the plant passes a copy of the state and stops a run below `V_MIN`.
6. With stock friction the Vanagon lifts a wheel near 0.8 g. Fix: `scale_friction`.
7. No drag or rolling resistance. Fix: `Resistance` adds both to dv_x/dt. (No handwheel:
   the sensor model multiplies by a steering ratio. The roll axis at ground level is kept.)
"""

from __future__ import annotations

import copy
import hashlib
import inspect
import math
import types
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import vehiclemodels.utils.tire_model as _tire_model
from vehiclemodels.init_mb import init_mb
from vehiclemodels.utils.steering_constraints import steering_constraints
from vehiclemodels.vehicle_dynamics_mb import vehicle_dynamics_mb

LIBRARY_VERSION = "3.0.2"
"""The commonroad-vehicle-models version these fixes were written against (pyproject pins it)."""

LIBRARY_SOURCE_SHA256: dict[str, str] = {
    "vehicle_dynamics_mb": "f78e168abf762a01136b7c13260caf2d3efc3757afd584c390ee5583c3d2bbf5",
    "formula_lateral": "ef941543bd7d3d77287f3a5a87c55673201882272c04a7b592288533a43b474a",
    "init_mb": "cd68b3269bc81143c8cf412df926c3b52433c824596aad9bc7051fb5fdaa06a7",
    "steering_constraints": "49e2dbdc18395276b320d9a0c466ed3447138df28e6645bb0ad54f688a4e8c01",
}
"""SHA-256 of `inspect.getsource` of each library function the fixes rely on."""

_LIBRARY_FUNCTIONS: dict[str, Callable[..., Any]] = {
    "vehicle_dynamics_mb": vehicle_dynamics_mb,
    "formula_lateral": _tire_model.formula_lateral,
    "init_mb": init_mb,
    "steering_constraints": steering_constraints,
}

F_Z_MIN = 1.0
"""Smallest normal force, N, any tyre formula sees (trap 2)."""

V_MIN = 1.0
"""Slowest forward speed, m/s, the plant integrates (trap 5; the library switches to a
kinematic model below 0.1 m/s and divides by the wheel speeds just above it)."""


def library_source_sha256(name: str) -> str:
    """SHA-256 hex digest of the source of the named library function."""
    return hashlib.sha256(inspect.getsource(_LIBRARY_FUNCTIONS[name]).encode()).hexdigest()


def library_version() -> str:
    """The installed commonroad-vehicle-models version."""
    from importlib.metadata import version

    return version("commonroad-vehicle-models")


# --- trap 1: continuous camber terms ----------------------------------------------------


def continuous_formula_lateral(alpha: float, gamma: float, F_z: float, p: Any) -> list[float]:
    """Pure-slip lateral force, N, and friction coefficient mu_y: `formula_lateral` without
    the sign(camber) offsets.

    The library's horizontal and vertical shifts are sign(gamma) (p_hy1 + p_hy3 |gamma|) and
    sign(gamma) F_z (p_vy1 + p_vy3 |gamma|); the p_hy1, p_vy1 parts jump by 2 p_hy1 rad
    and 2 p_vy1 F_z N as the camber crosses zero, which makes straight driving limit-cycle.
    Keeping p_hy3 gamma and F_z p_vy3 gamma (identical for gamma != 0 apart from the offsets)
    makes the force continuous. Returns [F_y, mu_y] like the library.
    """
    S_hy = p.p_hy3 * gamma
    S_vy = F_z * p.p_vy3 * gamma
    alpha_y = alpha + S_hy
    mu_y = p.p_dy1 * (1 - p.p_dy3 * gamma**2)
    C_y = p.p_cy1
    D_y = mu_y * F_z
    E_y = p.p_ey1
    K_y = F_z * p.p_ky1
    B_y = K_y / (C_y * D_y)
    F_y = D_y * math.sin(
        C_y * math.atan(B_y * alpha_y - E_y * (B_y * alpha_y - math.atan(B_y * alpha_y)))
    )
    return [F_y + S_vy, mu_y]


# --- trap 2: clamped normal forces in the tyre formulas ---------------------------------


def clamped_tyre_model(continuous_camber: bool = True) -> types.SimpleNamespace:
    """A stand-in for `vehiclemodels.utils.tire_model` whose formulas see max(F_z, F_Z_MIN).

    A lifted wheel then carries (almost) no tyre force instead of a reversed one.
    """
    lateral = continuous_formula_lateral if continuous_camber else _tire_model.formula_lateral

    def formula_longitudinal(kappa: float, gamma: float, F_z: float, p: Any) -> float:
        return _tire_model.formula_longitudinal(kappa, gamma, max(F_z, F_Z_MIN), p)

    def formula_lateral(alpha: float, gamma: float, F_z: float, p: Any) -> list[float]:
        return lateral(alpha, gamma, max(F_z, F_Z_MIN), p)

    def formula_lateral_comb(
        kappa: float, alpha: float, gamma: float, mu_y: float, F_z: float, F0_y: float, p: Any
    ) -> float:
        return _tire_model.formula_lateral_comb(
            kappa, alpha, gamma, mu_y, max(F_z, F_Z_MIN), F0_y, p
        )

    return types.SimpleNamespace(
        formula_longitudinal=formula_longitudinal,
        formula_lateral=formula_lateral,
        formula_longitudinal_comb=_tire_model.formula_longitudinal_comb,
        formula_lateral_comb=formula_lateral_comb,
    )


def unclamped_tyre_model(continuous_camber: bool = True) -> types.SimpleNamespace:
    """The library's tyre model, with only trap 1 fixed if `continuous_camber`."""
    return types.SimpleNamespace(
        formula_longitudinal=_tire_model.formula_longitudinal,
        formula_lateral=(
            continuous_formula_lateral if continuous_camber else _tire_model.formula_lateral
        ),
        formula_longitudinal_comb=_tire_model.formula_longitudinal_comb,
        formula_lateral_comb=_tire_model.formula_lateral_comb,
    )


# --- THE ONE PLACE THAT CHANGES A LIBRARY FUNCTION --------------------------------------


def patched_vehicle_dynamics_mb(
    clamp_fz: bool = True, continuous_camber: bool = True
) -> Callable[[list[float], list[float], Any], list[float]]:
    """A copy of `vehicle_dynamics_mb` whose `tireModel` global is the fixed tyre model.

    The copy shares the library's code object; only the name `tireModel` it looks up at
    call time is rebound (traps 1 and 2). The library module is not modified.
    """
    tyres = (
        clamped_tyre_model(continuous_camber)
        if clamp_fz
        else unclamped_tyre_model(continuous_camber)
    )
    env = dict(vehicle_dynamics_mb.__globals__)
    env["tireModel"] = tyres
    return types.FunctionType(vehicle_dynamics_mb.__code__, env, "vehicle_dynamics_mb_fixed")


# --- traps 3 and 6: parameter changes, on copies ------------------------------------------


def raise_steering_rate_limit(p: Any, v_max: float = 10.0) -> Any:
    """A copy of vehicle parameters `p` with the road-wheel steering rate limit +/- v_max, rad/s."""
    q = copy.deepcopy(p)
    q.steering.v_max = v_max
    q.steering.v_min = -v_max
    return q


def scale_friction(p: Any, scale: float) -> Any:
    """A copy of `p` with the tyres' peak friction (p_dx1, p_dy1) multiplied by `scale`.

    The cornering and slip stiffnesses are kept (the formulas' B factors absorb the change).
    """
    if not 0 < scale <= 2:
        raise ValueError(f"friction scale {scale}: must be in (0, 2]")
    q = copy.deepcopy(p)
    q.tire.p_dx1 *= scale
    q.tire.p_dy1 *= scale
    return q


# --- trap 7: drag and rolling resistance --------------------------------------------------


@dataclass(frozen=True, slots=True)
class Resistance:
    """Aerodynamic drag and rolling resistance the library leaves out.

    drag_area: c_d A, m^2 (a van: about 0.44 x 2.9 m^2); air_density kg/m^3; rolling
    coefficient C_rr, dimensionless.
    """

    drag_area: float = 1.3
    air_density: float = 1.2
    rolling: float = 0.012

    def deceleration(self, vx: float, mass: float, g: float = 9.81) -> float:
        """Resisting acceleration, m/s^2, opposing v_x (m/s) for a vehicle of `mass` kg."""
        aero = 0.5 * self.air_density * self.drag_area * vx * abs(vx) / mass
        # tanh instead of sign(): continuous through zero so the solver does not chatter
        return aero + self.rolling * g * math.tanh(vx / 0.5)
