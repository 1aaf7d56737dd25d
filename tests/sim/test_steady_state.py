"""The plant's steady cornering at 0.3 g matches what its parameters predict, and its signs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rollcan.sim import manoeuvres as m
from rollcan.sim import steady_state as ss
from rollcan.sim.plant import ROLL, YAW_RATE, Plant, PlantConfig
from rollcan.sim.run import simulate
from rollcan.sim.truth import Truth, truth_from_trajectory

V = 20.0  # m/s
AY = 0.3 * 9.81  # m/s^2


def _steady(vehicle: int, sign: float = 1.0) -> tuple[Plant, Truth, dict[str, float]]:
    plant = Plant(PlantConfig(vehicle=vehicle))
    steer = sign * ss.steer_for(plant.p, V, AY)
    traj = simulate(plant, m.steady_turn(V, steer))
    truth = truth_from_trajectory(traj, plant.p.R_w)
    last = truth.t > truth.t[-1] - 1.0  # the final second, settled
    means = {k: float(np.mean(truth.column(k)[last])) for k in ("phi", "ay", "r", "vx", "delta_f")}
    means.update({f"fz_{w}": float(np.mean(truth.column(f"fz_{w}")[last])) for w in ("fl", "fr")})
    means["ay_m"] = float(np.mean(truth.ay_m[last]))
    means["model_roll"] = float(np.mean(traj.x[last, ROLL]))
    means["model_yaw_rate"] = float(np.mean(traj.x[last, YAW_RATE]))
    return plant, truth, means


@pytest.fixture(scope="module", params=[3, 1, 2], ids=["vanagon", "escort", "bmw320i"])
def steady(request: pytest.FixtureRequest) -> tuple[Plant, Truth, dict[str, float]]:
    return _steady(request.param)


def test_settled(steady) -> None:
    _plant, truth, s = steady
    last = truth.t > truth.t[-1] - 1.0
    assert np.ptp(truth.phi[last]) < 0.01 * abs(s["phi"])
    assert s["ay"] == pytest.approx(AY, rel=0.1)  # near 0.3 g (the plant is near neutral)


def test_roll_gradient_matches_parameters(steady) -> None:
    plant, _truth, s = steady
    assert s["phi"] / s["ay"] == pytest.approx(ss.roll_gradient(plant.p), rel=0.10)


def test_understeer_matches_parameters(steady) -> None:
    """The steer the plant needs at ~0.3 g equals L/R + K_us a_y from its tyre parameters."""
    plant, _truth, s = steady
    L = plant.p.a + plant.p.b
    predicted = L * s["r"] / s["vx"] + ss.understeer_gradient(plant.p) * s["ay"]
    assert s["delta_f"] == pytest.approx(predicted, rel=0.10)


def test_iso_signs_in_a_left_turn() -> None:
    _plant, _truth, s = _steady(3, sign=+1.0)
    assert s["delta_f"] > 0 and s["r"] > 0 and s["ay"] > 0
    assert s["phi"] > 0  # rolls outward: right side down
    assert s["fz_fr"] > s["fz_fl"]  # the outside (right) wheels carry more
    assert s["ay_m"] > s["ay"]  # the body-fixed accelerometer over-reads by g sin(phi)
    assert s["ay_m"] == pytest.approx(s["ay"] * math.cos(s["phi"]) + 9.81 * math.sin(s["phi"]))
    # CommonRoad's own axes are SAE: the same left turn is a negative yaw rate there, and roll
    # (+ right side down in both conventions) keeps its sign
    assert s["model_yaw_rate"] < 0 and s["model_roll"] > 0


def test_right_turn_mirrors_left_turn() -> None:
    _p, _t, left = _steady(3, +1.0)
    _p, _t, right = _steady(3, -1.0)
    for key in ("phi", "ay", "r", "delta_f"):
        assert right[key] == pytest.approx(-left[key], rel=0.05)
