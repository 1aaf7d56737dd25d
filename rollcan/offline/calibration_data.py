"""The signals a calibration fits, taken from a log by the gateway's own decode and step.

`collect(log, config)` runs `rollcan.offline.replay.steps` (same codec, checks and speed
filter as the daemon) and keeps, per 10 ms loop step, the estimator inputs in SI units and
whether each was usable. Unusable values are replaced by the last usable one so the
model simulations see a continuous input; the masks say which samples may be fitted.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rollcan.estimation.signals import Input
from rollcan.gateway.config import GatewayConfig
from rollcan.offline.replay import steps
from rollcan.progress import Stream

_SIGNALS = {
    "delta_f": Input.STEER,
    "yaw_rate": Input.YAW_RATE,
    "ay_m": Input.LAT_ACCEL,
    "roll_rate": Input.ROLL_RATE,
}


@dataclass(frozen=True)
class CalibrationData:
    """Per-step arrays of one log, all of the same length n.

    t s (log time); dt s (the step); delta_f rad (road wheel, + left); yaw_rate rad/s;
    ay_m m/s^2 (body accelerometer); roll_rate rad/s; vx m/s (the gateway's filtered speed,
    eq. 9). `usable[name]` is a bool array per signal (vx: the speed filter's validity).
    """

    t: np.ndarray
    dt: float
    delta_f: np.ndarray
    yaw_rate: np.ndarray
    ay_m: np.ndarray
    roll_rate: np.ndarray
    vx: np.ndarray
    usable: dict[str, np.ndarray]

    @property
    def n(self) -> int:
        """Number of steps."""
        return len(self.t)

    @property
    def duration(self) -> float:
        """Log time covered, s."""
        return float(self.t[-1] - self.t[0]) if self.n else 0.0

    def usable_fraction(self, name: str) -> float:
        """Share of the steps in which signal `name` was usable, 0..1."""
        return float(np.mean(self.usable[name])) if self.n else 0.0


def collect(log: str | Path, config: GatewayConfig, progress: Stream = None) -> CalibrationData:
    """Run the gateway's steps over `log` and keep the calibration signals (`progress`:
    where to report the reading, rollcan.progress)."""
    t, vx, vx_ok = [], [], []
    values: dict[str, list[float]] = {name: [] for name in _SIGNALS}
    ok: dict[str, list[bool]] = {name: [] for name in _SIGNALS}
    for result in steps(log, config, progress=progress, label="calibrate: reading"):
        t.append(result.now)
        usable = result.inputs.usable_set()
        for name, flag in _SIGNALS.items():
            values[name].append(getattr(result.inputs, name))
            ok[name].append(bool(usable & flag))
        vx.append(result.states.vx)
        vx_ok.append(result.states.vx_valid)
    times = np.asarray(t, dtype=float)
    dt = float(np.median(np.diff(times))) if len(times) > 1 else config.period
    usable_arrays = {name: np.asarray(flags, dtype=bool) for name, flags in ok.items()}
    usable_arrays["vx"] = np.asarray(vx_ok, dtype=bool)
    filled = {name: _hold_last(np.asarray(values[name]), usable_arrays[name]) for name in _SIGNALS}
    return CalibrationData(
        t=times,
        dt=dt,
        vx=_hold_last(np.asarray(vx, dtype=float), usable_arrays["vx"]),
        usable=usable_arrays,
        **filled,
    )


def _hold_last(values: np.ndarray, usable: np.ndarray) -> np.ndarray:
    """`values` with each unusable sample replaced by the last usable one (0 before any)."""
    out = np.where(usable, values, 0.0).astype(float)
    idx = np.where(usable, np.arange(len(values)), 0)
    np.maximum.accumulate(idx, out=idx)
    return out[idx]  # before the first usable sample idx is 0, and out[0] is 0 there
