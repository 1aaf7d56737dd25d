"""The truth CSV: its columns, clock and kinematic consistency."""

from __future__ import annotations

import json

import numpy as np
import pytest

from rollcan.sim.truth import TRUTH_COLUMNS, read_truth_csv

G = 9.81


@pytest.fixture(scope="module")
def linear(scenario_files) -> dict[str, np.ndarray]:
    """The paper's 100 s linear-range drive (simulating it makes its tests `slow`)."""
    return read_truth_csv(scenario_files("linear").truth)


def test_columns_and_clock(scenario_files) -> None:
    path = scenario_files("fishhook").truth
    assert tuple(path.read_text().splitlines()[0].split(",")) == TRUTH_COLUMNS
    t = read_truth_csv(path)["t"]
    assert t[0] == 0.0
    assert np.allclose(np.diff(t), 0.01, atol=1e-9)


@pytest.mark.slow  # the linear drive
def test_kinematic_identity(linear) -> None:
    """dv_y/dt = a_y - r v_x on the 100 Hz truth, to 1e-2 m/s^2 rms."""
    t, vy = linear["t"], linear["vy"]
    dvy = np.gradient(vy, t)  # central differences inside
    residual = (dvy - (linear["ay"] - linear["r"] * linear["vx"]))[1:-1]
    rms = float(np.sqrt(np.mean(residual**2)))
    assert rms < 1e-2
    # and it is not trivially satisfied: the terms themselves are two orders larger
    assert float(np.sqrt(np.mean(linear["ay"] ** 2))) > 100 * rms


@pytest.mark.slow  # the linear drive
def test_roll_rate_is_the_derivative_of_roll(linear) -> None:
    dphi = np.gradient(linear["phi"], linear["t"])
    assert np.sqrt(np.mean((dphi - linear["p"])[1:-1] ** 2)) < 0.02 * np.std(linear["p"])


@pytest.mark.slow  # the linear drive
def test_accelerometer_reads_ay_cos_phi_plus_g_sin_phi(linear) -> None:
    """Up to the heave acceleration term, which is small in the linear range."""
    approx = linear["ay"] * np.cos(linear["phi"]) + G * np.sin(linear["phi"])
    assert np.max(np.abs(linear["ay_m"] - approx)) < 0.02
    assert np.mean(np.abs(linear["ay_m"])) > np.mean(np.abs(linear["ay"]))


@pytest.mark.slow  # the linear drive
def test_linear_range_matches_the_paper_protocol(scenario_files, linear) -> None:
    assert linear["t"][-1] == pytest.approx(100.0)
    assert 4.7 < linear["vx"].min() < 5.5 and 24.5 < linear["vx"].max() < 25.3
    assert np.max(np.abs(linear["ay"])) < 0.5 * G
    assert np.max(np.abs(linear["ay"])) > 0.25 * G  # it does reach the upper linear range
    assert not linear["wheel_lift"].any()
    side = json.loads(scenario_files("linear").sidecar.read_text())
    assert side["ended"] == "duration" and side["ended_at_lift_off"] is False


@pytest.mark.slow  # the linear drive
def test_normal_forces_carry_the_weight(linear) -> None:
    """Summed tyre loads equal m g on average (the plant repeats the library's F_z lines)."""
    from rollcan.sim.plant import Plant

    total = linear["fz_fl"] + linear["fz_fr"] + linear["fz_rl"] + linear["fz_rr"]
    assert np.mean(total) == pytest.approx(Plant().p.m * G, rel=2e-3)


@pytest.mark.parametrize("name", ["fishhook", "dlc"])
def test_the_rollover_index_ltr_is_the_plants_load_transfer(scenario_files, name):
    """The moment balance of rollcan.estimation.rollover, fed the plant's true a_y, roll
    and roll acceleration, gives the tyres' true LTR; without the roll-inertia term it is
    several times further off in these quick reversals."""
    from rollcan.estimation.config import EstimatorConfig
    from rollcan.estimation.rollover import RolloverMonitor
    from rollcan.offline.evaluate import true_ltr
    from rollcan.vehicle import VehicleParams

    truth = read_truth_csv(scenario_files(name).truth)
    monitor = RolloverMonitor(VehicleParams(), EstimatorConfig())
    roll_accel = np.gradient(truth["p"], truth["t"])
    states = list(zip(truth["ay"], truth["phi"], roll_accel, strict=True))
    dynamic = np.array([monitor.ltr(a, f, pd) for a, f, pd in states])
    static = np.array([monitor.ltr(a, f) for a, f, _ in states])
    reference = true_ltr(truth)

    def rms(x):
        return float(np.sqrt(np.mean((x - reference) ** 2)))

    assert rms(dynamic) < 0.035  # 0.027 (fishhook) seen
    assert rms(static) > 2.0 * rms(dynamic)
