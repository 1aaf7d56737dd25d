"""At parking speed v_y is the kinematics': judged against the simulator's truth on two
cars, with and without a steering sensor that reads relative to its start-up position."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from rollcan.estimation import Estimator
from rollcan.gateway.config import load_config
from rollcan.offline.evaluate import read_columns
from rollcan.offline.replay import replay
from rollcan.resources import package_data
from rollcan.studies.accuracy import VEHICLES
from rollcan.vehicle import load_vehicle

pytest.importorskip("vehiclemodels", reason="the simulator needs the sim extra")
pytestmark = pytest.mark.slow

from rollcan.sim.scenarios import run_scenario, write_scenario  # noqa: E402
from rollcan.sim.sensors import PRODUCTION, SensorModel  # noqa: E402

PARKING = 3.0
"""m/s: below it the study judges v_y against the no-slip truth (the issue's figure)."""
SENSORS = {
    "gyro": SensorModel(),
    "steering offset": SensorModel(steer_offset=5.0),
    "production, steering offset": replace(PRODUCTION, steer_offset=-5.0),
}


@pytest.fixture(scope="module", params=[3, 1], ids=lambda v: VEHICLES[v])
def parking_run(request, shared_simulator_runs):
    """(vehicle, run), kept for the session (tests/sim use the default vehicle's too)."""
    number = request.param
    return number, run_scenario("parking", number, cache=shared_simulator_runs)


@pytest.mark.parametrize("vehicle_file", ["toml", "calibrated.toml"])
@pytest.mark.parametrize("sensors", list(SENSORS))
def test_parking_speed_v_y_follows_the_kinematics(
    parking_run, sensors: str, vehicle_file: str, tmp_path: Path
) -> None:
    vehicle_number, run = parking_run
    vehicle = load_vehicle(
        package_data() / "vehicles" / f"{VEHICLES[vehicle_number]}.{vehicle_file}"
    )
    files = write_scenario(run, tmp_path / "log", sensors=SENSORS[sensors])
    replay(
        files.log, tmp_path / "replay", replace(load_config(None), vehicle=vehicle), progress=None
    )
    est = read_columns(tmp_path / "replay" / "estimates.csv")
    truth = read_columns(files.truth)
    vx, vy, r = (np.interp(est["t"], truth["t"], truth[k]) for k in ("vx", "vy", "r"))
    parking = vx < PARKING
    assert parking.mean() > 0.5  # the drive is mostly at parking speed
    # the premise: the tyres do not slip there (v_y = b r at the CG), and v_y is not small
    assert np.abs(vy - run.plant.p.b * r)[parking].max() < 0.02
    assert np.abs(vy[parking]).max() > 0.4
    error = est["vy"] - vy
    assert np.abs(error[parking]).max() <= 0.1
    assert np.sqrt(np.mean(error[parking] ** 2)) <= 0.03
    assert np.abs(error[~parking]).max() <= 0.1  # and on the pull-away to 6 m/s
    with (tmp_path / "replay" / "estimates.csv").open() as f:
        sources = np.array([line.split(",")[-2] for line in f][1:])
    # (after the first wheel-speed frames: before them v_x is not known)
    below = (est["vx"] < load_config(None).estimator.min_speed) & (est["t"] > 0.1)
    assert below.mean() > 0.5
    assert (sources[below] == Estimator.KINEMATIC.name).all()
