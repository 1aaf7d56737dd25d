"""Each CommonRoad trap fix (rollcan.sim.traps) is needed and works."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
import vehiclemodels.utils.tire_model as tire_model
from vehiclemodels.parameters_vehicle3 import parameters_vehicle3
from vehiclemodels.utils.steering_constraints import steering_constraints
from vehiclemodels.vehicle_dynamics_mb import vehicle_dynamics_mb

from rollcan.sim import manoeuvres as m
from rollcan.sim import traps
from rollcan.sim.plant import OMEGA, ROLL, VX, Plant, PlantConfig
from rollcan.sim.run import settle, simulate
from rollcan.sim.truth import read_truth_csv, truth_from_trajectory


@pytest.mark.parametrize("name", sorted(traps.LIBRARY_SOURCE_SHA256))
def test_library_functions_unchanged(name: str) -> None:
    """The fixes were written against this library source; a new version must be re-checked."""
    assert traps.library_version() == traps.LIBRARY_VERSION
    assert traps.library_source_sha256(name) == traps.LIBRARY_SOURCE_SHA256[name]


def test_patch_leaves_the_library_module_alone() -> None:
    fixed = traps.patched_vehicle_dynamics_mb()
    assert fixed.__code__ is vehicle_dynamics_mb.__code__
    assert vehicle_dynamics_mb.__globals__["tireModel"] is tire_model
    assert fixed.__globals__["tireModel"] is not tire_model


# --- trap 1 -------------------------------------------------------------------------------


def test_library_lateral_force_jumps_at_zero_camber_and_the_fix_does_not() -> None:
    tyre = parameters_vehicle3().tire
    fz, eps = 3800.0, 1e-9
    lib_jump = (
        tire_model.formula_lateral(0.0, eps, fz, tyre)[0]
        - tire_model.formula_lateral(0.0, -eps, fz, tyre)[0]
    )
    fixed_jump = (
        traps.continuous_formula_lateral(0.0, eps, fz, tyre)[0]
        - traps.continuous_formula_lateral(0.0, -eps, fz, tyre)[0]
    )
    assert abs(lib_jump) > 100.0  # N: 2 (p_hy1 K_y + p_vy1 F_z)
    assert abs(fixed_jump) < 1e-3


@pytest.mark.parametrize("gamma", [-0.05, -0.01, 0.02, 0.08])
def test_continuous_lateral_is_the_library_formula_without_the_offsets(gamma: float) -> None:
    tyre = copy.deepcopy(parameters_vehicle3().tire)
    tyre.p_hy1 = tyre.p_vy1 = 0.0
    for alpha in (-0.1, -0.01, 0.0, 0.03, 0.2):
        lib = tire_model.formula_lateral(alpha, gamma, 3500.0, tyre)
        assert traps.continuous_formula_lateral(alpha, gamma, 3500.0, tyre) == pytest.approx(lib)


def _straight_roll_swing(continuous_camber: bool) -> float:
    plant = Plant(PlantConfig(continuous_camber=continuous_camber))
    tr = truth_from_trajectory(simulate(plant, m.straight(20.0, 4.0)), plant.p.R_w)
    return math.degrees(float(np.ptp(tr.phi)))


def test_straight_driving_limit_cycles_with_the_library_tyre_and_not_with_the_fix() -> None:
    assert _straight_roll_swing(continuous_camber=False) > 0.1  # deg, peak to peak
    assert _straight_roll_swing(continuous_camber=True) < 0.01


# --- trap 2 -------------------------------------------------------------------------------


def test_negative_normal_force_reverses_library_tyre_force_but_not_clamped() -> None:
    tyre = parameters_vehicle3().tire
    alpha, gamma, fz = -0.05, 0.01, -800.0
    lib = tire_model.formula_lateral(alpha, gamma, fz, tyre)[0]
    lib_ok = tire_model.formula_lateral(alpha, gamma, 800.0, tyre)[0]
    assert np.sign(lib) == -np.sign(lib_ok)
    clamped = traps.clamped_tyre_model().formula_lateral(alpha, gamma, fz, tyre)[0]
    assert abs(clamped) <= 2 * traps.F_Z_MIN


# --- trap 3 -------------------------------------------------------------------------------


def test_stock_steering_rate_limit_would_slow_a_fishhook() -> None:
    road_rate = math.radians(720.0) / 16.0  # rad/s: 720 deg/s at the handwheel
    stock = parameters_vehicle3().steering
    assert steering_constraints(0.0, road_rate, stock) == pytest.approx(0.4)
    raised = traps.raise_steering_rate_limit(parameters_vehicle3()).steering
    assert steering_constraints(0.0, road_rate, raised) == pytest.approx(road_rate)


def test_fishhook_road_wheel_angle_moves_at_720_deg_per_s_handwheel(scenario_files) -> None:
    truth = read_truth_csv(scenario_files("fishhook").truth)
    rate = np.max(np.abs(np.diff(truth["delta_f"]) / np.diff(truth["t"])))
    assert rate == pytest.approx(math.radians(720.0) / 16.0, rel=0.02)


# --- trap 4 -------------------------------------------------------------------------------


def test_init_mb_is_not_an_equilibrium_and_settling_fixes_it() -> None:
    plant = Plant()
    heave_rates = slice(9, 23)  # pitch rate .. rear unsprung vertical velocity derivatives
    x0 = plant.initial_state(20.0)
    assert np.max(np.abs(plant.derivatives(x0, 0, 0, 0)[heave_rates])) > 1.0
    x1 = settle(plant, 20.0)
    assert np.max(np.abs(plant.derivatives(x1, 0, 0, 0)[heave_rates])) < 1e-2


# --- trap 5 -------------------------------------------------------------------------------


def test_library_writes_into_its_state_argument_and_the_plant_does_not() -> None:
    plant = Plant()
    x = plant.initial_state(10.0)
    x[OMEGA.start] = -1.0  # a negative wheel spin, which the library zeroes in place
    as_list = x.tolist()
    vehicle_dynamics_mb(as_list, [0.0, 0.0], plant.p)
    assert as_list[OMEGA.start] == 0.0
    before = x.copy()
    plant.derivatives(x, 0.0, 0.0, 0.0)
    assert np.array_equal(x, before)


def test_library_divides_by_zero_at_zero_wheel_speed() -> None:
    plant = Plant()
    x = plant.initial_state(0.5)
    x[5] = 1.0  # yaw rate: the inner rear wheel's ground speed is clamped to 0
    with pytest.raises(ZeroDivisionError):
        vehicle_dynamics_mb(x.tolist(), [0.0, 0.0], plant.p)


def test_a_run_stops_before_standstill() -> None:
    stop = m.Manoeuvre("stop", "brake to rest", 6.0, (0.0,), (0.0,), (0.0, 0.5, 4.5), (4, 4, 0))
    traj = simulate(Plant(), stop)
    assert traj.ended == "standstill"
    assert traj.x[-1, VX] < traps.V_MIN + 0.05
    assert traj.t[-1] < 4.5


# --- trap 6 -------------------------------------------------------------------------------


def test_friction_scale_scales_peak_force_not_cornering_stiffness() -> None:
    stock = parameters_vehicle3().tire
    scaled = traps.scale_friction(parameters_vehicle3(), 0.65).tire
    alphas = np.linspace(0.0, 0.5, 501)
    peak = [max(abs(traps.continuous_formula_lateral(-a, 0.0, 4000.0, t)[0]) for a in alphas)
            for t in (stock, scaled)]  # fmt: skip
    assert peak[1] / peak[0] == pytest.approx(0.65, rel=1e-3)
    small = [traps.continuous_formula_lateral(-1e-4, 0.0, 4000.0, t)[0] for t in (stock, scaled)]
    assert small[1] == pytest.approx(small[0], rel=1e-3)


def test_fishhook_lifts_a_wheel_on_stock_friction_but_not_scaled() -> None:
    def min_fz(friction: float) -> float:
        man = m.fishhook(2.4719, 16.0, friction_scale=friction)
        return float(simulate(Plant(PlantConfig(friction_scale=friction)), man).fz.min())

    assert min_fz(1.0) < 50.0
    assert min_fz(0.65) > 50.0


# --- trap 7 -------------------------------------------------------------------------------


def test_coasting_decelerates_by_drag_and_rolling_resistance() -> None:
    coast = m.Manoeuvre("coast", "coast", 3.0, (0.0,), (0.0,), (0.0,), (25.0,), coast_from=0.0)
    plant = Plant()
    traj = simulate(plant, coast)
    v = traj.x[:, VX]
    decel = (v[0] - v[-1]) / (traj.t[-1] - traj.t[0])
    expected = plant.config.resistance.deceleration(float(v.mean()), plant.p.m)
    assert decel == pytest.approx(expected, rel=0.05)
    assert abs(traj.x[:, ROLL]).max() < 1e-3
