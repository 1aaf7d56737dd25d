"""A drive's inputs on one time grid, held and smoothed, with the kinematics they imply.

Each input is held from each stored value until its next one (as the gateway's store
holds it) and marked usable where that value is fresh (no older than the input's
timeout) and its sensor marked it valid. Regressions use the values smoothed by a
centred moving average (`SMOOTH` s), which removes sensor noise and the messages' phase
differences but not the drive's manoeuvres (steering up to about 1.5 Hz).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rollcan.gateway.schema import InputMapping
from rollcan.offline.commission.series import DecodedDrive

STEP = 0.01
"""Grid step, s."""
SMOOTH = 0.2
"""Width of the moving average, s."""
WHEELS = ("wheel_fl", "wheel_fr", "wheel_rl", "wheel_rr")


@dataclass
class Grid:
    """Per-step arrays (SI) of the inputs a drive has, `usable` masks, and the step."""

    t: np.ndarray
    raw: dict[str, np.ndarray]
    smooth: dict[str, np.ndarray]
    usable: dict[str, np.ndarray]

    @property
    def n(self) -> int:
        """Number of grid steps."""
        return int(self.t.size)

    def has(self, *names: str) -> bool:
        """True if every input named has some usable value."""
        return all(name in self.raw and bool(self.usable[name].any()) for name in names)

    def both(self, *names: str) -> np.ndarray:
        """Steps where every input named is usable (all False if one is missing)."""
        mask = np.ones(self.n, dtype=bool)
        for name in names:
            mask &= self.usable.get(name, np.zeros(self.n, dtype=bool))
        return mask

    def corrected(self, factors: dict[str, tuple[float, float]]) -> Grid:
        """A copy with input `name` replaced by a * value + b for (a, b) in `factors`."""
        raw, smooth = dict(self.raw), dict(self.smooth)
        for name, (a, b) in factors.items():
            if name in raw:
                raw[name] = a * raw[name] + b
                smooth[name] = a * smooth[name] + b
        return Grid(self.t, raw, smooth, self.usable)


def smooth(values: np.ndarray, usable: np.ndarray, width: int) -> np.ndarray:
    """Centred moving average of the usable values over `width` steps (NaN where none); a
    drive shorter than `width` is averaged over its length."""
    width = min(width, values.size)
    if width <= 1:
        return np.where(usable, values, np.nan)
    v = np.where(usable, values, 0.0)
    kernel = np.ones(width)
    num = np.convolve(v, kernel, mode="same")
    den = np.convolve(usable.astype(float), kernel, mode="same")
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > width / 2, num / np.maximum(den, 1e-12), np.nan)


def make_grid(drive: DecodedDrive, mappings: tuple[InputMapping, ...]) -> Grid:
    """The drive's inputs on a `STEP` grid from its first frame to its last."""
    t = np.arange(drive.t0, drive.t1 + STEP / 2, STEP)
    width = max(1, round(SMOOTH / STEP))
    raw, sm, usable = {}, {}, {}
    for m in mappings:
        s = drive.series[m.name]
        if s.n == 0:
            continue
        idx = np.searchsorted(s.t, t, side="right") - 1
        has = idx >= 0
        at = np.maximum(idx, 0)
        fresh = has & (t - s.t[at] <= m.timeout) & s.valid[at]
        values = np.where(fresh, s.value[at], 0.0)
        raw[m.name] = values
        usable[m.name] = fresh
        sm[m.name] = smooth(values, fresh, width)
    return Grid(t, raw, sm, usable)
