"""Synthesised input logs and decoding of rollcan's output frames, for the gateway tests."""

from __future__ import annotations

import math
from collections.abc import Callable

import can

from rollcan.estimation.signals import ALL_INPUTS, Inputs
from rollcan.gateway.config import GatewayConfig, load_database
from rollcan.gateway.input_frame_encoder import InputFrameEncoder
from rollcan.vehicle import VehicleParams

_ROLL_GAIN = VehicleParams().roll_coefficients().roll_gain  # rad per m/s^2, quasi-static


def _noise(t: float, scale: float) -> float:
    """A deterministic stand-in for sensor noise, a few DBC steps (real sensors are never
    exact: the bank takes a value that repeats to the bit while the car moves as stuck)."""
    return scale * (math.sin(397.0 * t) + math.sin(811.0 * t + 1.0))


def left_turn(t: float) -> Inputs:
    """A steady left turn at 15 m/s, steering ramped in over 1 s: a_y,m about 3.3 m/s^2.

    The roll rate is the quasi-static one (roll gain x d a_y,m / dt), so the inputs agree
    with each other and the estimators do not depend much on how often they are stepped.
    """
    ramp = min(t, 1.0)
    r = 0.2 * ramp
    v = 15.0
    phi = 0.027 * ramp
    ay_m = v * r + 9.81 * math.sin(phi)
    slope = (v * 0.2 + 9.81 * 0.027) if t < 1.0 else 0.0  # d a_y,m / dt, m/s^3
    return Inputs(
        delta_f=0.05 * ramp,
        wheel_fl=v - 0.15 * ramp,
        wheel_fr=v + 0.15 * ramp,
        wheel_rl=v - 0.15 * ramp,
        wheel_rr=v + 0.15 * ramp,
        yaw_rate=r + _noise(t, 3e-4),
        ay_m=ay_m + _noise(t, 0.005),
        ax_m=0.0,
        roll_rate=_ROLL_GAIN * slope + _noise(t, 3e-4),
        valid=ALL_INPUTS,
    )


def synthesise(
    config: GatewayConfig,
    motion: Callable[[float], Inputs],
    duration: float,
    t0: float = 0.0,
    drop: Callable[[str, float], bool] | None = None,
) -> list[can.Message]:
    """Input frames of every mapped message at its DBC period, time-ordered.

    Counters and CRCs as the project DBC defines them; `drop(message, t)` leaves frames out.
    """
    encoder = InputFrameEncoder(load_database(config.dbc), config.inputs)
    periods = {m.message: m.period for m in config.inputs}
    frames = []
    for name, period in periods.items():
        for k in range(round(duration / period)):
            t = k * period
            if drop is not None and drop(name, t):
                continue
            frames.append(encoder.encode(motion(t), t0 + t, name))
    frames.sort(key=lambda m: m.timestamp)
    return frames


def decode_outputs(config: GatewayConfig, frames: list[can.Message]) -> list[dict]:
    """Decode rollcan's own frames; each dict gets "_name" and "_t"."""
    db = load_database(config.output.dbc)
    names = {config.output.state_message, config.output.warning_message}
    out = []
    for f in frames:
        try:
            message = db.get_message_by_frame_id(f.arbitration_id)
        except KeyError:
            continue
        if message.name in names:
            values = message.decode(f.data, decode_choices=False)
            out.append({**values, "_name": message.name, "_t": f.timestamp})
    return out
