"""The simulator's tilted roads: gravity in the road frame, checked against statics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rollcan.sim import manoeuvres as m
from rollcan.sim.plant import G, Plant, PlantConfig
from rollcan.sim.road import Road, smooth_steps
from rollcan.sim.run import simulate
from rollcan.sim.truth import truth_from_trajectory

BANK = math.radians(3.0)
V = 20.0


def _drive(road: Road, seconds: float = 14.0, speed: float = V, vehicle: int = 2):
    man = m.Manoeuvre("test", "test road", seconds, (0.0,), (0.0,), (0.0,), (speed,), road=road)
    plant = Plant(PlantConfig(vehicle=vehicle))
    traj = simulate(plant, man)
    return plant, truth_from_trajectory(traj, plant.p.R_w)


@pytest.fixture(scope="module")
def banked():
    """Straight, level for 40 m, then a 3 deg bank (right side down) from 40 to 100 m."""
    road = Road(400.0, bank=smooth_steps([(40.0, 60.0, BANK)]))
    return _drive(road)


def test_on_a_constant_bank_the_accelerometer_reads_gravity_and_the_tyres_carry_its_normal(
    banked,
):
    plant, truth = banked
    hold = truth.t > 8.0  # well past the ramp (ends at 100 m, 5 s)
    assert np.allclose(truth.bank[hold], BANK, atol=1e-9)
    phi = truth.phi[hold]
    # the suspension rolls the body a little further down the slope, as in a turn of g sin(bank)
    assert 0.0 < phi.mean() < math.radians(0.6)
    ay_m = truth.ay_m[hold]
    assert ay_m.mean() == pytest.approx(G * math.sin(BANK) + G * math.sin(phi.mean()), abs=0.02)
    weight = plant.p.m * G
    assert truth.fz[hold].sum(axis=1).mean() == pytest.approx(weight * math.cos(BANK), rel=2e-4)
    assert abs(truth.ay[hold]).max() < 0.02  # the car goes straight: no true lateral accel
    assert truth.phi_abs[hold] == pytest.approx(phi + BANK)


def test_the_roll_gyro_reads_the_roads_roll_rate_where_the_bank_ramps(banked):
    _, truth = banked
    ramp = (truth.t > 2.5) & (truth.t < 4.5)
    # the road's rate along the cosine ramp, and its integral the bank
    assert truth.bank_rate[ramp].max() > math.radians(1.0)
    assert np.trapezoid(truth.bank_rate, truth.t) == pytest.approx(BANK, rel=0.01)


def test_the_driver_holds_the_lane_on_the_slope(banked):
    _, truth = banked
    # a crab down the slope (v_y < 0: the body's velocity points right of its nose)
    hold = truth.t > 8.0
    assert truth.vy[hold].mean() < -0.005
    assert abs(truth.r[hold]).max() < math.radians(0.5)


def test_on_a_grade_the_longitudinal_accelerometer_reads_gravity():
    grade = math.atan(0.08)
    road = Road(400.0, grade=smooth_steps([(40.0, 60.0, grade)]))
    _, truth = _drive(road)
    hold = truth.t > 8.0
    assert np.allclose(truth.grade[hold], grade, atol=1e-9)
    assert truth.vx[hold] == pytest.approx(V, abs=0.1)  # the speed holder feeds the grade forward
    # at constant speed the specific force is gravity's (and the body's small pitch)
    assert truth.ax_m[hold].mean() == pytest.approx(G * math.sin(grade), abs=0.1)
