"""A loop that stalls, a dt that jitters, a minimum speed of zero: the bank stays sane."""

from __future__ import annotations

import math
import random

import pytest

from rollcan.estimation import EstimatorBank, EstimatorConfig
from rollcan.estimation.config import MIN_SPEED_FLOOR
from rollcan.estimation.signals import ALL_INPUTS, Input, Inputs
from rollcan.vehicle import ConfigError, VehicleParams

_DEG = math.pi / 180.0


def turn(v: float = 15.0) -> Inputs:
    """A steady left turn at `v` m/s (a_y,m about 2.9 m/s^2 at 15 m/s), the wheels' speeds
    and the yaw gyro agreeing (the outer wheels r * track / 2 faster)."""
    r = 0.18 * v / 15.0
    half = r * VehicleParams().track / 2
    return Inputs(
        delta_f=0.03,
        wheel_fl=v - half,
        wheel_fr=v + half,
        wheel_rl=v - half,
        wheel_rr=v + half,
        yaw_rate=r,
        ay_m=r * v + 0.2,
        roll_rate=0.0,
        valid=ALL_INPUTS,
    )


def test_a_30_s_step_after_a_hold_restarts_instead_of_diverging() -> None:
    """Ten steps with E1/E3 held (no steering angle), then one 30 s step, then 3 s."""
    bank = EstimatorBank(VehicleParams())
    for _ in range(300):
        bank.step(turn(), 0.01)
    no_steering = turn()
    no_steering.valid &= ~Input.STEER
    for _ in range(10):
        states = bank.step(no_steering, 0.01)
        assert not states.restarted
    states = bank.step(turn(), 30.0)
    assert states.restarted
    after = [bank.step(turn(), 0.01) for _ in range(300)]
    assert not any(s.restarted for s in after)
    # Stepped through instead, the 30 s step leaves v_y 1.2 m/s, roll 13 deg, 110 deg/s here.
    assert max(abs(s.e3_vy) for s in after) < 1.0
    assert max(abs(s.e3_phi) for s in after) < 5 * _DEG
    assert max(abs(s.e3_p) for s in after) < 20 * _DEG  # the restart into a turn: 12 seen
    assert max(abs(s.e1_phi) for s in after) < 5 * _DEG
    # And it finds the turn it was in before the stall again.
    assert after[-1].phi == pytest.approx(after[-1].e4_phi, abs=0.1 * _DEG)
    assert after[-1].phi > 0.5 * _DEG


@pytest.mark.parametrize("stall", [1.5, 30.0, 3600.0, 1e9])
def test_a_stall_of_any_length_restarts_every_estimator(stall: float) -> None:
    bank = EstimatorBank(VehicleParams())
    for _ in range(100):
        bank.step(turn(), 0.01)
    learnt = bank.adaptation_state()
    states = bank.step(turn(), stall)
    assert states.restarted
    values = [v for v in vars_of(states) if isinstance(v, float)]
    assert all(math.isfinite(v) for v in values if not math.isinf(states.time_to_rollover))
    # as at start-up, with what it had learnt of the car (sensor biases, roll model) kept
    fresh_bank = EstimatorBank(VehicleParams())
    fresh_bank.restore_adaptation(learnt)
    fresh = fresh_bank.step(turn(), 0.01)
    assert states.e3_phi == fresh.e3_phi and states.vy_new == fresh.vy_new


def test_a_step_of_max_dt_is_a_step_not_a_restart() -> None:
    config = EstimatorConfig()
    bank = EstimatorBank(VehicleParams(), config)
    bank.step(turn(), 0.01)
    assert not bank.step(turn(), config.max_dt).restarted
    assert bank.step(turn(), config.max_dt * 1.0001).restarted


def vars_of(states) -> list:
    return [getattr(states, name) for name in states.__slots__]


@pytest.mark.parametrize("min_speed", [0.0, 0.01, MIN_SPEED_FLOOR / 2])
def test_a_minimum_speed_too_low_for_the_3dof_model_is_refused(min_speed: float) -> None:
    with pytest.raises(ConfigError, match="min_speed"):
        EstimatorConfig(min_speed=min_speed)


def test_the_lowest_minimum_speed_runs_through_standstill() -> None:
    """min_speed at its floor: crawling, stopping and starting never raise."""
    bank = EstimatorBank(VehicleParams(), EstimatorConfig(min_speed=MIN_SPEED_FLOOR))
    for k in range(3000):
        v = max(0.0, 0.5 * math.sin(k / 300))  # 0 .. 0.5 m/s and standstill
        states = bank.step(turn(v), 0.01)
        assert math.isfinite(states.e1_vy) and math.isfinite(states.e3_phi)


def test_a_jittery_dt_shares_the_discretisations() -> None:
    """+-1 us (and +-20 us) of jitter on a 10 ms step: a few discretisations, not one a step."""
    rng = random.Random(4)
    for jitter in (1e-6, 2e-5):
        bank = EstimatorBank(VehicleParams())
        exact = EstimatorBank(VehicleParams())
        for _ in range(2000):
            states = bank.step(turn(), 0.01 + rng.uniform(-jitter, jitter))
            reference = exact.step(turn(), 0.01)
        # 0.1 % bins: +-20 us around 10 ms spans at most 5 of them.
        assert len(bank.e1.model) <= 5
        assert len(bank.e4.model.cache) <= 5
        # Sharing a bin costs nothing visible against the exact steps.
        assert states.e1_phi == pytest.approx(reference.e1_phi, rel=1e-3)
        assert states.e2_phi == pytest.approx(reference.e2_phi, rel=1e-3)
