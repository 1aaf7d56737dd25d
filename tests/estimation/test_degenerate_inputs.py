"""Degenerate inputs never raise and never produce NaN; the flags say what happened."""

import math
from dataclasses import fields, replace

import pytest

from rollcan.estimation import (
    ALL_INPUTS,
    Estimator,
    EstimatorBank,
    EstimatorConfig,
    Input,
    Inputs,
    States,
)
from rollcan.estimation.signals import AGE_FIELD, INPUT_OF_FIELD
from rollcan.vehicle import VehicleParams

DT = 0.01
TURN = Inputs(
    delta_f=0.03,
    wheel_fl=20.0,
    wheel_fr=20.0,
    wheel_rl=20.0,
    wheel_rr=20.0,
    yaw_rate=0.2,
    ay_m=4.0,
    ax_m=0.0,
    roll_rate=0.0,
    valid=ALL_INPUTS,
)
VALUE_FIELDS = [f.name for f in fields(Inputs) if f.name in INPUT_OF_FIELD]
AGE_FIELDS = list(AGE_FIELD.values())


def assert_all_finite(s: States) -> None:
    for f in fields(s):
        value = getattr(s, f.name)
        if isinstance(value, float) and f.name != "time_to_rollover":
            assert math.isfinite(value), f"{f.name} = {value}"
    assert not math.isnan(s.time_to_rollover)


def run(bank, inputs, steps):
    for _ in range(steps):
        s = bank.step(inputs, DT)
        assert_all_finite(s)
    return s


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, -1.0, 1e300])
@pytest.mark.parametrize("name", AGE_FIELDS)
def test_any_sample_age_leaves_the_outputs_finite_and_recovers(name, bad):
    bank = EstimatorBank(VehicleParams())
    run(bank, TURN, 50)
    run(bank, replace(TURN, **{name: bad}), 50)
    s = run(bank, TURN, 200)
    assert s.phi_source is Estimator.E5 and s.vy_source is Estimator.E6


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("name", VALUE_FIELDS)
def test_non_finite_value_in_any_input_is_ignored_and_flagged(name, bad):
    bank = EstimatorBank(VehicleParams())
    run(bank, TURN, 50)
    s = run(bank, replace(TURN, **{name: bad}), 50)
    flag = INPUT_OF_FIELD[name]
    assert not s.used & flag
    s = run(bank, TURN, 50)  # and it recovers
    assert s.phi_source is Estimator.E5 and s.vy_source is Estimator.E6
    assert s.used & flag or flag is Input.LONG_ACCEL  # a_x,m is decoded, no estimator uses it


def test_standstill_holds_the_3dof_filters_and_flags_low_speed():
    bank = EstimatorBank(VehicleParams())
    stopped = replace(TURN, wheel_fl=0.0, wheel_fr=0.0, wheel_rl=0.0, wheel_rr=0.0, yaw_rate=0.0)
    s = run(bank, stopped, 200)
    assert s.low_speed
    assert s.e1_vy == 0.0 and s.e3_vy == 0.0
    assert s.phi_source is Estimator.E5  # the 1-DOF model needs no speed


def test_reversing_is_treated_as_outside_the_3dof_model():
    bank = EstimatorBank(VehicleParams())
    reverse = replace(TURN, wheel_fl=-5.0, wheel_fr=-5.0, wheel_rl=-5.0, wheel_rr=-5.0)
    s = run(bank, reverse, 200)
    assert s.low_speed and s.vx < 0


@pytest.mark.parametrize(
    ("primary", "with_gyro", "without_gyro"),
    [("rollcan", Estimator.E5, Estimator.E5), ("paper", Estimator.E2, Estimator.E4)],
)
def test_roll_rate_sensor_that_comes_and_goes_switches_primary_roll(
    primary, with_gyro, without_gyro
):
    bank = EstimatorBank(VehicleParams(), EstimatorConfig(primary=primary))
    without = replace(TURN, valid=ALL_INPUTS & ~Input.ROLL_RATE)
    for k in range(600):
        gyro = (k // 100) % 2 == 0
        s = bank.step(TURN if gyro else without, DT)
        assert_all_finite(s)
        assert s.phi_source is (with_gyro if gyro else without_gyro)
        assert bool(s.used & Input.ROLL_RATE) == gyro


def test_nothing_valid_holds_primaries_and_flags_them_invalid():
    bank = EstimatorBank(VehicleParams())
    before = run(bank, TURN, 200)
    s = run(bank, replace(TURN, valid=Input(0)), 10)
    assert s.phi_source is Estimator.NONE and not s.phi_valid
    assert s.vy_source is Estimator.NONE and not s.vy_valid
    assert not s.vx_valid and s.vx == pytest.approx(before.vx)
    assert s.phi == pytest.approx(before.phi)


def test_huge_finite_values_do_not_poison_the_filters():
    bank = EstimatorBank(VehicleParams())
    run(bank, replace(TURN, ay_m=1e300, yaw_rate=1e300, delta_f=1e300), 20)
    s = run(bank, TURN, 300)
    assert abs(s.phi) < 0.2


def test_invalid_dt_is_a_caller_error():
    bank = EstimatorBank(VehicleParams())
    for dt in (0.0, -0.01, math.nan):
        with pytest.raises(ValueError, match="dt"):
            bank.step(TURN, dt)
