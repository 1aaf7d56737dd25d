"""The road's bank and grade estimates (rollcan.estimation.road_tilt): the bank follows a
bank, and a manoeuvre's onset, seen before the steady test trips, is undone; the grade is
held outside quasi-steady driving."""

from __future__ import annotations

import math

import pytest

from rollcan.estimation.road_tilt import RoadBank, RoadGrade
from rollcan.vehicle import G

DT = 0.01
VX = 20.0


def _run(bank: RoadBank, seconds: float, ay_m: float, delta: float = 0.0, vy_rate: float = 0.0):
    """Straight (yaw rate 0) at VX with a_y,m, a road-wheel angle and the model's dv_y/dt
    held for `seconds`; the bank after each step."""
    out = []
    for _ in range(round(seconds / DT)):
        out.append(bank.step(ay_m, 0.0, VX, vy_rate, 0.0, delta, DT))
    return out


def test_it_follows_a_bank_once_settled():
    bank = RoadBank()
    beta = math.radians(3.0)
    track = _run(bank, 3.0, G * math.sin(beta))
    assert track[round(0.9 / DT)] == 0.0  # held until settled (1 s of steady driving)
    assert bank.settled and track[-1] == pytest.approx(beta, rel=0.01)


def test_a_manoeuvre_seen_before_the_steady_test_trips_is_undone():
    bank = RoadBank()
    _run(bank, 5.0, 0.0)  # level and settled
    # the onset: a_y,m moves 0.3 s before the steering rate trips the test
    onset = _run(bank, 0.3, 1.0)
    assert abs(onset[-1]) > math.radians(1.0)  # the low-pass took it for bank
    after = _run(bank, 0.01, 1.0, delta=0.01)  # 1 rad/s of steering: a manoeuvre
    assert not bank.settled
    assert abs(after[-1]) < math.radians(0.05)  # back to the level road's estimate


def test_a_stretch_ended_by_the_models_own_settling_is_kept():
    """dv_y/dt beyond its bound (which the bank estimate itself moves through the model)
    ends the stretch without undoing it: undone, a bank estimate that is far off could
    never converge."""
    bank = RoadBank()
    beta = math.radians(3.0)
    _run(bank, 3.0, G * math.sin(beta))
    held = _run(bank, 0.01, G * math.sin(beta), vy_rate=1.0)
    assert not bank.settled and held[-1] == pytest.approx(beta, rel=0.01)


def test_the_grade_is_read_when_steady_and_held_in_a_manoeuvre():
    grade = RoadGrade()
    slope = math.radians(5.0)
    for _ in range(300):  # 3 s at 20 m/s up a 5 deg slope, the speed held
        grade.step(G * math.sin(slope), VX, DT)
    assert grade.valid and grade.grade == pytest.approx(slope, rel=0.01)
    # a limit manoeuvre: a_x,m and the wheels part by 5 m/s^2; held, not valid
    for _ in range(100):
        grade.step(G * math.sin(slope) + 5.0, VX, DT, steady=False)
    assert not grade.valid and grade.grade == pytest.approx(slope, rel=0.01)
