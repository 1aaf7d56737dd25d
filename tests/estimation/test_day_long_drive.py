"""A simulated 24-hour drive through the estimator bank, as fast as it runs.

Synthetic, self-consistent inputs (a steady bicycle model's yaw rate, lateral velocity
and lateral acceleration,
the quasi-static roll rate, sensor noise) drive EstimatorBank directly, not the
multi-body simulator, in ten-minute segments of every kind a long run sees: cornering,
standstill, reversing, dropouts of each input, a stuck sensor, large sensor biases, dt
jitter and overruns, and one 30 s stall. Stepped at 10 Hz (a day at 100 Hz takes some five minutes
here; the filters take any step up to max_dt). Checked: no NaN or inf ever, covariances
symmetric positive definite, every estimate and integrator bounded, and every degraded
interval flagged in the output (`used`, `low_speed`, `restarted`, `phi_valid`).
"""

from __future__ import annotations

import math
import operator

import numpy as np
import pytest

from rollcan.estimation import EstimatorBank
from rollcan.estimation.kalman import unpacked
from rollcan.estimation.signals import ALL_INPUTS, Input, Inputs
from rollcan.vehicle import VehicleParams

DAY = 24 * 3600.0
DT = 0.1  # s, nominal step
SEGMENT = 600.0  # s
KINDS = (
    "corner",
    "standstill",
    "corner",
    "reverse",
    "dropout",
    "corner",
    "stuck",
    "bias",
    "corner",
    "dropout_all",
)
_DEG = math.pi / 180.0
_SAMPLE = EstimatorBank(VehicleParams()).step(Inputs(), DT)
_FLOATS = [
    n
    for n in _SAMPLE.__slots__
    if isinstance(getattr(_SAMPLE, n), float) and n != "time_to_rollover"
]
"""Every float output that must stay finite (time to rollover is inf when not predicted)."""

# Bounds on this drive (true |v_y| < 1 m/s, |phi| < 3 deg). The lateral-velocity
# integrators are bounded by their input error times their time constant: with the bias
# segment's errors (a_y,m 1 m/s^2, yaw rate 2 deg/s at up to 28 m/s, the roll estimate's
# g sin(phi)) about 3.5 m/s^2, times tau_vy 3 s for eq. (7) and (10), times E6's free
# leak of 10 s; a frozen sensor (the "stuck" segment) feeds E6 a similar error.
BOUNDS = {
    "phi": 0.35,  # rad (20 deg)
    "p": 2.0,  # rad/s
    "vx": 40.0,  # m/s
    "e1_vy": 10.0,
    "e3_vy": 10.0,
    "e1_phi": 0.35,
    "e3_phi": 0.35,
    "e2_phi": 0.35,
    "e4_phi": 0.35,
    "e5_phi": 0.35,
    "vy_old": 20.0,  # m/s
    "vy_new": 20.0,
    "e6_vy": 40.0,
    "vy": 40.0,
    "e5_gyro_bias": 0.2,  # rad/s
    "e5_accel_bias": 3.0,  # m/s^2
}
_peak_values = operator.attrgetter(*BOUNDS)
_float_values = operator.attrgetter(*_FLOATS)


def _segment(kind: str, n: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Inputs for one segment: arrays of SI values and the valid bits per step."""
    vehicle = VehicleParams()
    t = np.arange(n) * DT
    if kind == "standstill":
        v = np.zeros(n)
    elif kind == "reverse":
        v = -2.5 * np.ones(n)
    else:
        v = 8.0 + 20.0 * (0.5 + 0.5 * np.sin(2 * math.pi * t / 300.0 + rng.uniform(0, 6)))
    delta = 0.04 * np.sin(2 * math.pi * t / rng.uniform(4.0, 20.0)) * (kind != "standstill")
    k_us = vehicle.understeer_gradient()
    r = v * delta / (vehicle.wheelbase + k_us * v * np.abs(v))
    # the steady bicycle model's lateral velocity, so that a_y, r v_x and dv_y/dt agree
    vy = r * (
        vehicle.b - vehicle.mass * vehicle.a * v * np.abs(v) / (vehicle.wheelbase * vehicle.C_r)
    )
    ay = v * r + np.gradient(vy, DT)
    phi = vehicle.roll_coefficients().roll_gain * ay
    p = np.gradient(phi, DT)
    noise = {"r": 0.2 * _DEG, "ay": 0.08, "p": 0.2 * _DEG, "w": 0.05, "d": 0.1 * _DEG / 16}
    out = {
        "delta_f": delta + rng.normal(0, noise["d"], n),
        "yaw_rate": r + rng.normal(0, noise["r"], n),
        "ay_m": ay + 9.81 * np.sin(phi) + rng.normal(0, noise["ay"], n),
        "ax_m": rng.normal(0, 0.1, n),
        "roll_rate": p + rng.normal(0, noise["p"], n),
    }
    half = vehicle.track / 2 * r
    for name, side in (("fl", -1), ("fr", 1), ("rl", -1), ("rr", 1)):
        out[f"wheel_{name}"] = v + side * half + rng.normal(0, noise["w"], n)
    valid = np.full(n, int(ALL_INPUTS))
    if kind == "dropout":
        for flag in (Input.LAT_ACCEL, Input.ROLL_RATE, Input.YAW_RATE, Input.STEER):
            start = rng.integers(0, n - 600)
            valid[start : start + rng.integers(50, 600)] &= ~int(flag)
    elif kind == "dropout_all":
        valid[n // 3 : n // 3 + 900] = 0
    elif kind == "stuck":
        start = rng.integers(0, n - 600)
        for name in ("yaw_rate", "ay_m", "roll_rate"):
            out[name][start : start + 600] = out[name][start]  # frozen, still marked valid
    elif kind == "bias":
        out["yaw_rate"] += 2.0 * _DEG
        out["ay_m"] += 1.0
        out["roll_rate"] -= 3.0 * _DEG
    out["valid"] = valid
    return out


def _check_covariances(bank: EstimatorBank) -> None:
    for packed, n in ((bank.e1.kf.P, 4), (bank.e3.kf.P, 4), (bank.e2.kf.P, 2), (bank.e5.kf.P, 4)):
        P = unpacked(packed, n)  # stored packed: symmetric by construction
        assert np.all(np.isfinite(P)) and np.allclose(P, P.T)
        assert np.linalg.eigvalsh(P).min() > 0.0, P
    p11, p12, p22 = bank.e6.covariance
    assert p11 > 0 and p22 > 0 and p11 * p22 - p12 * p12 > 0


@pytest.mark.slow
def test_a_day_of_driving_stays_finite_bounded_and_flagged() -> None:
    rng = np.random.default_rng(13)
    bank = EstimatorBank(VehicleParams())
    peaks = dict.fromkeys(BOUNDS, 0.0)
    flagged = {"dropout": 0, "low_speed": 0, "restart": 0, "no_source": 0}
    steps = 0
    stalled = False
    t = 0.0
    segment = 0
    while t < DAY:
        kind = KINDS[segment % len(KINDS)]
        n = int(SEGMENT / DT)
        seg = _segment(kind, n, rng)
        names = [k for k in seg if k != "valid"]
        columns = [seg[k].tolist() for k in names]
        valid = seg["valid"].tolist()
        # dt: +-50 us of jitter on each step, and 1 % overruns (the live loop skips one or
        # two deadlines and hands over their time).
        jitter = rng.uniform(-50e-6, 50e-6, n) + DT * rng.choice(
            [0, 1, 2], n, p=[0.99, 0.008, 0.002]
        )
        jitter = jitter.tolist()
        peaks_now = np.zeros((n, len(BOUNDS)))
        for i in range(n):
            inputs = Inputs(**{k: col[i] for k, col in zip(names, columns, strict=True)})
            inputs.valid = Input(valid[i])
            dt = DT + jitter[i]
            if not stalled and t > DAY / 2 and kind == "corner":
                dt, stalled = 30.0, True  # the live loop stalled for 30 s
            states = bank.step(inputs, dt)
            steps += 1
            t += dt
            assert math.isfinite(sum(_float_values(states))), (t, kind)  # NaN/inf spread
            assert not math.isnan(states.time_to_rollover)
            peaks_now[i] = _peak_values(states)
            # Every degraded step says so.
            missing = int(ALL_INPUTS & ~Input.LONG_ACCEL) & ~valid[i]
            if missing:
                assert not int(states.used) & missing
                flagged["dropout"] += 1
            if kind in ("standstill", "reverse") and i > 50:
                assert states.low_speed
                flagged["low_speed"] += 1
            if dt > bank.config.max_dt:
                assert states.restarted
                flagged["restart"] += 1
            if valid[i] == 0:
                assert not states.phi_valid and not states.vy_valid
                flagged["no_source"] += 1
            if steps % 5000 == 0:
                _check_covariances(bank)
        for name, peak in zip(BOUNDS, np.abs(peaks_now).max(axis=0), strict=True):
            peaks[name] = max(peaks[name], float(peak))
        segment += 1
    _check_covariances(bank)
    print(f"{steps} steps, {t / 3600:.1f} h; peaks {peaks}; flagged {flagged}")
    assert stalled and flagged["restart"] == 1
    assert all(flagged[k] > 100 for k in ("dropout", "low_speed", "no_source"))
    for name, bound in BOUNDS.items():
        assert peaks[name] < bound, (name, peaks[name])


def test_a_stuck_sensor_interval_is_flagged() -> None:
    rng = np.random.default_rng(5)
    bank = EstimatorBank(VehicleParams())
    for kind in ("corner", "stuck"):
        seg = _segment(kind, int(SEGMENT / DT), rng)
        names = [k for k in seg if k != "valid"]
        for i in range(len(seg["valid"])):
            inputs = Inputs(**{k: float(seg[k][i]) for k in names})
            inputs.valid = Input(int(seg["valid"][i]))
            states = bank.step(inputs, DT)
            if kind == "stuck" and abs(states.vy) > 3.0:
                assert not states.vy_valid, f"v_y {states.vy:.1f} m/s, flagged valid"
