"""The production-car sensor model: what the vehicle's ECUs would put on the bus.

Values are physical, in the DBC's units (deg, km/h, deg/s, m/s^2); `rollcan.sim.canlog`
quantises and encodes them. Each message is sampled at its own period and phase on the
500 Hz truth grid; its timestamp is that sample time plus a uniform jitter. Noise is white
Gaussian from one seeded numpy Generator, drawn in a fixed order, so the same seed gives
the same frames.

  handwheel  = steering_ratio * delta_f (+ left) + steer_offset, noise steer_noise
  wheels     = R_w omega per wheel, km/h, noise wheel_noise each
  yaw rate   = body z rate, r cos(phi) (pitch neglected), + bias + noise
  lat accel  = ay_m (truth) + bias + noise;  long accel = ax_m + bias + noise
  roll rate  = p + bank rate + bias + noise (+ right side down; a gyro reads the absolute
               roll rate, the road's too); optional
Each value is then quantised to its step, if the model has one (a production ECU sends
coarse steps: `PRODUCTION`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from rollcan.sim.run import DT
from rollcan.sim.truth import Truth

KMH_PER_MPS = 3.6


@dataclass(frozen=True, slots=True)
class SensorModel:
    """Sensor rates, noise (rms) and biases. Defaults are the ones the accuracy targets are
    judged with. Angles in deg, rates deg/s, accelerations m/s^2, speeds km/h,
    periods and phases s, jitter s (half-width of a uniform distribution)."""

    steering_ratio: float = 16.0
    steer_noise: float = 0.0
    # deg handwheel: a sensor that reads relative to its position at start-up
    steer_offset: float = 0.0
    steer_period: float = 0.010
    wheel_noise: float = 0.05
    wheel_period: float = 0.020
    yaw_bias: float = 0.3
    yaw_noise: float = 0.2
    lat_bias: float = 0.05
    lat_noise: float = 0.08
    long_bias: float = 0.0
    long_noise: float = 0.08
    imu_period: float = 0.010
    roll_rate: bool = True
    roll_bias: float = 0.2
    roll_noise: float = 0.2
    jitter: float = 0.0003
    # quantisation steps of the values sent (0: as fine as the project DBC carries them)
    steer_step: float = 0.0  # deg handwheel
    yaw_step: float = 0.0  # deg/s
    lat_step: float = 0.0  # m/s^2
    long_step: float = 0.0  # m/s^2
    # phases within the period, s: spread so frames do not share a timestamp
    steer_phase: float = 0.0
    imu_phase: float = 0.002
    roll_phase: float = 0.004
    wheel_phase: float = 0.006

    def summary(self) -> dict[str, object]:
        """The parameters, for the JSON sidecar."""
        return asdict(self)


PRODUCTION = SensorModel(
    roll_rate=False,
    steer_step=1.5,
    yaw_step=0.244,
    lat_step=0.036,
    long_step=0.036,
    wheel_period=0.020,
)
"""A production chassis bus: no roll-rate sensor, and the steps of one maker's DBC as
opendbc ships it (a 10-bit yaw rate of 0.244 deg/s, lateral and longitudinal acceleration
of 0.036 m/s^2, a handwheel angle of 1.5 deg per bit); wheel speeds at 50 Hz."""

PROFILES = {"default": SensorModel(), "production": PRODUCTION}
"""Named sensor models (`rollcan simulate --sensors NAME`)."""


def _quantised(values: np.ndarray, step: float) -> np.ndarray:
    return np.round(values / step) * step if step > 0 else values


@dataclass
class Samples:
    """One message's samples: nominal times t (s), timestamps (s) and signal arrays."""

    t: np.ndarray
    timestamp: np.ndarray
    signals: dict[str, np.ndarray]


def _grid(truth: Truth, period: float, phase: float) -> np.ndarray:
    """Indices into the 500 Hz truth of the sample times phase, phase + period, ..."""
    step, offset = round(period / DT), round(phase / DT)
    if abs(step * DT - period) > 1e-9 or abs(offset * DT - phase) > 1e-9:
        raise ValueError(f"period {period} s and phase {phase} s must be multiples of {DT} s")
    return np.arange(offset, len(truth.t), step)


def sample(truth: Truth, model: SensorModel, seed: int) -> dict[str, Samples]:
    """Sensor samples per DBC message name (STEERING, WHEEL_SPEEDS, IMU_YAW_ACCEL, IMU_ROLL)."""
    rng = np.random.default_rng(seed)
    out: dict[str, Samples] = {}

    def stamps(idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        t = truth.t[idx]
        ts = t + rng.uniform(-model.jitter, model.jitter, size=len(t))
        # the log's clock starts at 0 with the first frame (ASC and BLF writers store time
        # relative to their first frame, so this keeps every format on the truth's clock)
        if t[0] == 0.0:
            ts[0] = 0.0
        return t, np.maximum(ts, 0.0)

    def noise(n: int, rms: float) -> np.ndarray:
        return rng.normal(0.0, rms, size=n) if rms > 0 else np.zeros(n)

    idx = _grid(truth, model.steer_period, model.steer_phase)
    t, ts = stamps(idx)
    hw = np.degrees(truth.delta_f[idx]) * model.steering_ratio + model.steer_offset
    hw = hw + noise(len(idx), model.steer_noise)
    out["STEERING"] = Samples(t, ts, {"SteeringWheelAngle": _quantised(hw, model.steer_step)})

    idx = _grid(truth, model.imu_period, model.imu_phase)
    t, ts = stamps(idx)
    n = len(idx)
    yaw = np.degrees(truth.r[idx] * np.cos(truth.phi[idx]))
    out["IMU_YAW_ACCEL"] = Samples(
        t,
        ts,
        {
            "YawRate": _quantised(yaw + model.yaw_bias + noise(n, model.yaw_noise), model.yaw_step),
            "LatAccel": _quantised(
                truth.ay_m[idx] + model.lat_bias + noise(n, model.lat_noise), model.lat_step
            ),
            "LongAccel": _quantised(
                truth.ax_m[idx] + model.long_bias + noise(n, model.long_noise), model.long_step
            ),
        },
    )

    if model.roll_rate:
        idx = _grid(truth, model.imu_period, model.roll_phase)
        t, ts = stamps(idx)
        roll = (
            np.degrees(truth.p[idx] + truth.bank_rate[idx])
            + model.roll_bias
            + noise(len(idx), model.roll_noise)
        )
        out["IMU_ROLL"] = Samples(t, ts, {"RollRate": roll})

    idx = _grid(truth, model.wheel_period, model.wheel_phase)
    t, ts = stamps(idx)
    names = ("WheelSpeedFL", "WheelSpeedFR", "WheelSpeedRL", "WheelSpeedRR")
    wheels = {
        name: truth.wheel_speed[idx, k] * KMH_PER_MPS + noise(len(idx), model.wheel_noise)
        for k, name in enumerate(names)
    }
    out["WHEEL_SPEEDS"] = Samples(t, ts, wheels)
    return out
