"""Section 1: microseconds per EstimatorBank.step and per estimator, vs plain filterpy.

Each rollcan estimator is set beside a filterpy KalmanFilter predict/update of the same
size (states, measurements, one input), measured in the same run. The output encoding of
a step (OutputEncoder.encode: the state, warning and road frames) is set beside the same
encoder on cantools' Message.encode path.

Usage (this section alone): .venv/bin/python scripts/bench_step.py
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from bench_common import Figure, fmt, per_call_us
from filterpy.kalman import KalmanFilter

from rollcan.estimation import ALL_INPUTS, EstimatorBank, EstimatorConfig, Input, Inputs
from rollcan.estimation.roll_1dof import OpenLoopRoll, RollRateKF
from rollcan.estimation.roll_bias_kf import RollBiasKF
from rollcan.estimation.speed import SpeedFilter
from rollcan.estimation.yaw_roll_kf import YawRollKF
from rollcan.gateway.config import OutputConfig, load_database
from rollcan.gateway.counts import Counts
from rollcan.gateway.output_encoder import OutputEncoder
from rollcan.vehicle import VehicleParams

DT = 0.01


def turn_inputs(k: int) -> Inputs:
    """A weave at 20 m/s with every input valid (all estimators run, E5 not straight)."""
    s = math.sin(0.02 * k)
    return Inputs(
        delta_f=0.03 * s,
        wheel_fl=20.0 + 0.01 * s,
        wheel_fr=20.0,
        wheel_rl=20.0,
        wheel_rr=20.0,
        yaw_rate=0.2 * s,
        ay_m=4.0 * s,
        roll_rate=0.05 * s,
        valid=ALL_INPUTS,
    )


def filterpy_step(dim_x: int, dim_z: int, updates: int = 1) -> Callable[[int], None]:
    """filterpy predict (one input) and `updates` updates of `dim_z` measurements."""
    kf = KalmanFilter(dim_x=dim_x, dim_z=dim_z, dim_u=1)
    kf.F = np.eye(dim_x) * 0.999
    kf.B = np.ones((dim_x, 1)) * 1e-3
    kf.H = np.eye(dim_z, dim_x)
    kf.Q *= 1e-4
    kf.R *= 1e-3
    u = np.array([[1.0]])
    z = np.ones((dim_z, 1))

    def step(_k: int) -> None:
        kf.predict(u=u)
        for _ in range(updates):
            kf.update(z)

    return step


def filterpy_predict(dim_x: int) -> Callable[[int], None]:
    """filterpy predict only (the open-loop filters' counterpart)."""
    kf = KalmanFilter(dim_x=dim_x, dim_z=1, dim_u=1)
    kf.F = np.eye(dim_x) * 0.999
    kf.B = np.ones((dim_x, 1)) * 1e-3
    u = np.array([[1.0]])
    return lambda _k: kf.predict(u=u)


class _CantoolsEncoder(OutputEncoder):
    packed = False  # every frame through cantools' Message.encode (the encoder before)


def encode_figures(bank: EstimatorBank, inputs: list[Inputs], repeats: int) -> list[Figure]:
    """us per OutputEncoder.encode (3 frames) of the weave's States, rollcan vs cantools."""
    states = [bank.step(x, DT) for x in inputs]
    output = OutputConfig()
    db = load_database(output.dbc)
    faults = Input(0)  # every input fresh, as in the weave
    ours_enc, cantools_enc = (
        OutputEncoder(db, output, Counts()),
        _CantoolsEncoder(db, output, Counts()),
    )
    for k, s in enumerate(states):
        a, b = (e.encode(s, faults, False, k * DT) for e in (ours_enc, cantools_enc))
        if [bytes(m.data) for m in a] != [bytes(m.data) for m in b]:
            raise RuntimeError(f"step {k}: the packed frames differ from cantools'")
    runs = {}
    for name, cls in (("rollcan", OutputEncoder), ("cantools", _CantoolsEncoder)):
        encode = cls(db, output, Counts()).encode
        runs[name] = per_call_us(
            lambda k, encode=encode: encode(states[k], faults, False, k * DT), len(states), repeats
        )
    peer = Figure(
        "1 step", "output encode per step: cantools Message.encode", "us", runs["cantools"]
    )
    ours = Figure(
        "1 step", "output encode per step: rollcan OutputEncoder.encode", "us", runs["rollcan"]
    )
    ours.note = "vs cantools Message.encode (same frames, same run)"
    ours.extra["peer_us"] = peer.median
    peer.note = "OutputEncoder, packed=False: each frame through cantools"
    return [ours, peer]


def run(steps: int = 3000, repeats: int = 7) -> list[Figure]:
    """The step-cost figures (us per call), each bank/estimator beside its filterpy peer."""
    vehicle = VehicleParams()
    config = EstimatorConfig()
    roll = vehicle.roll_coefficients()
    inputs = [turn_inputs(k) for k in range(steps)]
    bank = EstimatorBank(vehicle, config)
    bank_rc = EstimatorBank(vehicle, EstimatorConfig(primary="rollcan"))
    e1 = YawRollKF(vehicle, config, uses_roll_rate=True)
    e3 = YawRollKF(vehicle, config, uses_roll_rate=False)
    e2 = RollRateKF(roll, config)
    e4 = OpenLoopRoll(roll)
    e5 = RollBiasKF(roll, config)
    speed = SpeedFilter(config.speed_filter_hz, config.speed_filter_zeta, config.speed_filter_dv1)

    def sin(k: int) -> float:
        return math.sin(0.02 * k)

    cases: list[tuple[str, Callable[[int], object], str]] = [
        ("EstimatorBank.step, default config", lambda k: bank.step(inputs[k], DT), ""),
        (
            'EstimatorBank.step, primary="rollcan"',
            lambda k: bank_rc.step(inputs[k], DT),
            "",
        ),
        (
            "E1 3-DOF KF, z=[r,p]",
            lambda k: e1.step(20.0, 0.03 * sin(k), DT, 0.2 * sin(k), 0.05 * sin(k)),
            "filterpy 4 states, 2 meas.",
        ),
        (
            "E3 3-DOF KF, z=[r]",
            lambda k: e3.step(20.0, 0.03 * sin(k), DT, 0.2 * sin(k), None),
            "filterpy 4 states, 1 meas.",
        ),
        (
            "E2 1-DOF KF, z=[p]",
            lambda k: e2.step(4.0 * sin(k), DT, 0.05 * sin(k)),
            "filterpy 2 states, 1 meas.",
        ),
        ("E4 1-DOF open loop", lambda k: e4.step(4.0 * sin(k), DT), "filterpy 2 states, predict"),
        (
            "E5 bias KF, z=[p] + straight pseudo-meas.",
            lambda k: e5.step(0.1 * sin(k), DT, 0.05 * sin(k), True),
            "filterpy 4 states, 2 x 1 meas.",
        ),
        ("speed filter (9)", lambda k: speed.step(20.0 + sin(k), DT), "filterpy 2 states, predict"),
    ]
    peers: dict[str, Callable[[int], object]] = {
        "filterpy 4 states, 2 meas.": filterpy_step(4, 2),
        "filterpy 4 states, 1 meas.": filterpy_step(4, 1),
        "filterpy 2 states, 1 meas.": filterpy_step(2, 1),
        "filterpy 2 states, predict": filterpy_predict(2),
        "filterpy 4 states, 2 x 1 meas.": filterpy_step(4, 1, updates=2),
    }
    figures: list[Figure] = []
    peer_runs = {name: per_call_us(fn, steps, repeats) for name, fn in peers.items()}
    for name, fn, peer in cases:
        runs = per_call_us(fn, steps, repeats)
        fig = Figure("1 step", name, "us", runs)
        if peer:
            fig.note = f"vs {peer}"
            fig.extra["peer_us"] = Figure("", peer, "us", peer_runs[peer]).median
        figures.append(fig)
    for name, runs in peer_runs.items():
        figures.append(Figure("1 step", name, "us", runs, note="filterpy 2.0, same run"))
    figures += encode_figures(EstimatorBank(vehicle, config), inputs, repeats)
    return figures


if __name__ == "__main__":
    for f in run():
        peer = f.extra.get("peer_us")
        ratio = f"  ratio {f.median / peer:.2f}" if peer else ""
        print(f"{f.name}: {fmt(f.median)} {f.unit} ({f.spread}){ratio}  {f.note}")
