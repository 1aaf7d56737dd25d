"""The pieces of rollcan commission on made-up data: the solver's choice (and its refusal
to guess), the standstill bias, the excitation test of a fit, the period check."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rollcan.gateway.config import load_config
from rollcan.gateway.counts import Counts
from rollcan.offline.commission import health, kinematics, road, solve, steering
from rollcan.offline.commission.findings import Status
from rollcan.offline.commission.fits import Fit, fit
from rollcan.offline.commission.grid import STEP, WHEELS, Grid
from rollcan.offline.commission.relations import TOLERANCE, Relation
from rollcan.offline.commission.series import DecodedDrive, InputSeries


def _relation(name: str, slope: float, corr: float = 0.99) -> Relation:
    f = Fit((slope, 0.0), (0.01, 0.01), corr, 4000, 40.0, 1.0, 1.0, 0.1)
    return Relation(name, f, TOLERANCE[name])


ALL = {"ay_m", "v", "yaw_rate", "ax_m", "roll_rate", "swap_rear", "swap_front"}


def test_the_fewest_changes_win() -> None:
    rels = {
        "lat": _relation("lat", 1.0 / 57.3),
        "yaw_rear": _relation("yaw_rear", 57.3),
        "yaw_front": _relation("yaw_front", 57.3),
        "long": _relation("long", 0.95),
        "roll": _relation("roll", 1.0),
    }
    sol = solve.solve(rels, ALL)
    assert list(sol.factors) == ["yaw_rate"]
    k, what = sol.factors["yaw_rate"]
    assert k == pytest.approx(180 / math.pi) and what == "deg for rad"


def test_a_correct_set_needs_no_change() -> None:
    rels = {n: _relation(n, s) for n, s in (("lat", 1.1), ("yaw_rear", 0.9), ("long", 0.95))}
    assert solve.solve(rels, ALL).consistent


def test_what_the_drive_cannot_tell_is_not_guessed() -> None:
    # only the lateral relation judged: a_y,m's sign and the yaw rate's explain it alike
    rels = {"lat": _relation("lat", -1.05), "roll": _relation("roll", -1.0, corr=0.3)}
    sol = solve.solve(rels, ALL)
    assert not sol.factors and not sol.consistent
    assert {tuple(a) for a in sol.ambiguous} == {("ay_m",), ("yaw_rate",)}


def test_a_failure_no_unit_explains() -> None:
    rels = {"lat": _relation("lat", 0.6), "long": _relation("long", 0.95)}
    sol = solve.solve(rels, ALL)
    assert sol.unexplained and not sol.factors


def _grid(n: int, **columns: np.ndarray) -> Grid:
    t = np.arange(n) * STEP
    usable = {k: np.ones(n, dtype=bool) for k in columns}
    return Grid(t, dict(columns), dict(columns), usable)


def test_the_yaw_bias_at_standstill() -> None:
    rng = np.random.default_rng(1)
    n = 500  # 5 s standing
    bias = math.radians(0.8)
    columns = {w: np.zeros(n) for w in WHEELS}
    columns["yaw_rate"] = bias + rng.normal(0, math.radians(0.2), n)
    still = steering.standstill_bias(_grid(n, **columns))
    assert still is not None
    mean, se, seconds = still
    assert seconds == pytest.approx(n * STEP)
    assert abs(mean - bias) < 4 * se
    [finding] = steering._bias_findings(_grid(n, **columns), None, None)
    assert finding.status is Status.PROBLEM and "standstill" in finding.message
    assert finding.corrections[0].offset == pytest.approx(-mean)
    columns["yaw_rate"] = columns["yaw_rate"] - bias  # the same gyro without its bias
    [finding] = steering._bias_findings(_grid(n, **columns), None, None)
    assert finding.status is Status.OK and not finding.corrections


def test_a_fit_needs_samples_and_reports_its_share() -> None:
    rng = np.random.default_rng(2)
    x = rng.normal(0, 1, 6000)
    y = 2.0 * x + 0.5 + rng.normal(0, 0.1, x.size)
    mask = np.zeros(x.size, dtype=bool)
    mask[:3000] = True
    f = fit(y, [x, np.ones(x.size)], mask, x.size)
    assert f is not None
    assert f.coef[0] == pytest.approx(2.0, abs=5 * f.se[0])
    assert f.share == pytest.approx(0.5) and f.seconds == pytest.approx(30.0)
    few = np.zeros(x.size, dtype=bool)
    few[:50] = True
    assert fit(y, [x, np.ones(x.size)], few, x.size) is None


def test_each_message_period_against_the_config() -> None:
    config = load_config(None)
    arrivals = {m.message: np.arange(0, 10, m.period) for m in config.inputs}
    arrivals["WHEEL_SPEEDS"] = np.arange(0, 10, 0.04)  # twice the configured 20 ms
    series = {
        m.name: InputSeries(np.arange(0, 10, 0.01), np.zeros(1000), np.ones(1000, bool))
        for m in config.inputs
    }
    drive = DecodedDrive(series, arrivals, Counts(), 0.0, 10.0)
    grid = _grid(1000, **{m.name: np.zeros(1000) for m in config.inputs})
    found = {f.check: f for f in health.supply(drive, grid, config)}
    assert found["WHEEL_SPEEDS.period"].status is Status.PROBLEM
    assert {c.period for c in found["WHEEL_SPEEDS.period"].corrections} == {0.04}
    assert found["STEERING.period"].status is Status.OK


def _banked_drive(ay_peak: float, bank_deg: float, wiggle: float = 0.3, seconds: float = 60.0):
    """v_x r of curves both ways (ay_peak m/s^2, 20 s each way) with lane keeping (wiggle
    m/s^2 at 0.7 Hz), and a_y,m = 1.05 v_x r + g sin of a bank that follows each curve to
    its inside (bank_deg), ramping with it."""
    rng = np.random.default_rng(3)
    t = np.arange(0.0, seconds, STEP)
    curve = np.clip(1.5 * np.sin(2 * np.pi * 0.05 * t), -1, 1)
    vr = ay_peak * curve + wiggle * np.sin(2 * np.pi * 0.7 * t)
    bank = -math.radians(bank_deg) * curve
    ay = 1.05 * vr + 9.81 * np.sin(bank) + rng.normal(0, 0.05, t.size)
    return ay, vr, np.ones(t.size, dtype=bool)


def _lat(ay: np.ndarray, vr: np.ndarray, mask: np.ndarray) -> Relation:
    f = fit(ay, [vr, np.ones(ay.size)], mask, ay.size)
    return Relation("lat", f, TOLERANCE["lat"], road=road.road_allowance(ay, vr, mask))


def test_a_bank_is_explained_and_a_flipped_sign_or_a_unit_is_not() -> None:
    ay, vr, mask = _banked_drive(3.5, 7.0)
    rel = _lat(ay, vr, mask)
    assert rel.slope < math.exp(-TOLERANCE["lat"])  # a plain fit reads the bank as scale
    assert rel.usable and rel.holds  # the road term explains it
    words, ev = rel.road.describe(1.0, *rel.window(1.0))
    assert 5.5 < ev["road_bank_deg"] < 8.0 and ev["road_share_over_1deg"] > 0.5
    assert "8 deg" in words
    flipped = _lat(-ay, vr, mask)
    assert flipped.usable and not flipped.holds and flipped.holds_for(-1.0)
    in_g = _lat(ay / 9.81, vr, mask)  # a_y,m mapped in g
    assert in_g.usable and not in_g.holds and in_g.holds_for(1 / 9.81)
    kmh = _lat(ay, 3.6 * vr, mask)  # the wheels in km/h taken for m/s
    assert not kmh.holds and kmh.holds_for(1 / 3.6)


def test_a_drive_the_road_alone_could_give_cannot_judge_the_lateral_relation() -> None:
    # Slow curves of 0.4 m/s^2 on a level road: a bank of 2.5 deg gives as much, and a
    # flipped sign would be explained too: the relation does not judge.
    ay, vr, mask = _banked_drive(0.4, 0.0, wiggle=0.0)
    rel = _lat(ay, vr, mask)
    assert rel.fit is not None and rel.fit.corr > 0.9
    assert not rel.road.one_sign and not rel.usable
    assert rel.road.explains(-1.3, -0.8)
    # The same curves with lane keeping: faster than a bank changes, they tell the sign.
    ay, vr, mask = _banked_drive(0.4, 0.0)
    rel = _lat(ay, vr, mask)
    assert rel.usable and rel.holds and not rel.holds_for(-1.0)


def test_the_understeer_gradient_set_by_the_front_stiffness() -> None:
    vehicle = load_config(None).vehicle
    for k in (-0.001, 0.0, 0.0008, 0.004):
        changed = kinematics.with_understeer(vehicle, k)
        assert changed is not None and changed.C_r == vehicle.C_r
        assert changed.understeer_gradient() == pytest.approx(k, abs=1e-12)
    assert kinematics.with_understeer(vehicle, -1.0) is None  # no C_f > 0 gives it
