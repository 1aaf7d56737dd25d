"""solve_ivp (the generator's integrator) agrees with fixed-step RK4 at 1 kHz."""

from __future__ import annotations

import dataclasses

import numpy as np

from rollcan.sim.plant import ROLL, VX, VY, YAW_RATE, Plant, PlantConfig
from rollcan.sim.run import RK4_DT, accel_demand, rk4_step, settle, simulate
from rollcan.sim.scenarios import manoeuvre_for


def test_rk45_matches_rk4_through_the_fishhook_steer() -> None:
    man = dataclasses.replace(manoeuvre_for("fishhook"), duration=1.6)  # both steer ramps
    plant = Plant(PlantConfig(friction_scale=man.friction_scale))
    traj = simulate(plant, man)

    def steer_fn(t: float) -> tuple[float, float]:
        s, sr = man.steer_at(t)
        return -s, -sr

    x = settle(plant, man.v0)
    ref = [x]
    for n in range(round(man.duration / RK4_DT)):
        x = rk4_step(plant, x, n * RK4_DT, steer_fn, lambda t, vx: accel_demand(plant, man, t, vx))
        ref.append(x)
    ref = np.array(ref)[:: round(traj.t[1] / RK4_DT)]
    assert ref.shape == traj.x.shape
    assert np.max(np.abs(ref[:, VY] - traj.x[:, VY])) < 1e-3  # m/s
    assert np.max(np.abs(ref[:, YAW_RATE] - traj.x[:, YAW_RATE])) < 1e-3  # rad/s
    assert np.max(np.abs(ref[:, ROLL] - traj.x[:, ROLL])) < 1e-4  # rad
    assert np.max(np.abs(ref[:, VX] - traj.x[:, VX])) < 1e-3
    assert np.max(np.abs(traj.x[:, YAW_RATE])) > 0.3  # the comparison spans real motion
