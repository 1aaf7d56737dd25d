"""The daemon's recorded frames against an offline replay of the same log (run_frames).

The daemon steps on its own clock, at a phase to the log that nobody chooses, and takes
each frame at the first step after it arrived, a few milliseconds late; the offline replay
steps on the log's clock. So a live step is compared with the offline steps within
REACH steps of the log time it had seen. A value may lie outside the offline values of
those steps by the largest change between two of them (one step of phase) plus an
allowance for sampling noisy sensors at another phase (JITTER). The allowances are
3-7x the largest excess seen in the VM (LatVelocity 0.03 m/s, RollRate 0.2 deg/s,
RollAngle 0.07 deg, RolloverIndex 0.015) and far below what a wrong unit, sign, scale or
lost frames give (degrees, not hundredths). LatVelocity's is twice that: it integrates,
so a longer step in a starved guest stays in it for a while (CI once saw 0.11 m/s, at
10 m/s in the fishhook's spin-out, where a sign error would miss by 20).

Warning levels must be among the offline levels of those steps, except one level up or
down where the offline index came within the index allowance of the boundary between
the two (a threshold to enter, the threshold minus the hysteresis to leave) in those
steps or within the hold time before them: there the hysteresis and hold time turn a
noise-sized index difference into a level held longer or shorter, which the same log
replayed at another loop phase shows on the host too.

A step right after skipped deadlines (a gap between the daemon's frames of more than
SKIP_GAP periods: the guest was starved; sends jitter by up to about 0.8 period there)
ran the estimator with a longer dt than the offline replay does (one such step in the VM
sent a roll angle 0.9 deg off, the next was back): its values are not compared, and the
caller checks how many steps were.
"""

from __future__ import annotations

import bisect
import itertools
import math
from dataclasses import dataclass

import can
from cantools.database.can import Database

from rollcan.estimation import estimator_config_from_dict
from rollcan.gateway.step import Gateway, run_frames

STATE_ID, WARNING_ID = 0x3A0, 0x3A1
REACH = 2
"""Steps of tolerance either side."""
STATE_SIGNALS = {"RollAngle": 0.2, "RollRate": 1.0, "LatVelocity": 0.2, "LongVelocity": 0.2}
"""ROLLCAN_STATE signals compared -> JITTER allowance (deg, deg/s, m/s, m/s)."""
WARNING_SIGNALS = {"RolloverIndex": 0.05}
SKIP_GAP = 1.8
"""ROLLCAN_WARNING signals compared -> JITTER allowance; levels must match exactly."""


@dataclass
class Comparison:
    compared: int
    """Live steps compared (those while the log played)."""
    misses: list[str]
    live_onsets: dict[int, int]
    """Warning level -> the offline step index at which the daemon first sent it."""
    offline_onsets: dict[int, int]
    live_max_level: int
    offline_max_level: int
    after_gap: int
    """Live steps not compared because deadlines were skipped just before them."""


def _decode(db: Database, frame_id: int, data: bytes) -> dict:
    return db.decode_message(frame_id, data, decode_choices=False)


def compare_with_replay(
    db: Database, gateway: Gateway, log: list[can.Message], recorded: list[can.Message]
) -> Comparison:
    """Compare `recorded` (candump of the bus while `log` played) with run_frames(log)."""
    estimator = gateway.config.estimator  # EstimatorConfig (a plain table in earlier versions)
    if isinstance(estimator, dict):
        estimator = estimator_config_from_dict(estimator)
    thresholds = (estimator.ltr_caution, estimator.ltr_warning, estimator.ltr_critical)
    index_jitter = WARNING_SIGNALS["RolloverIndex"]

    hold_steps = math.ceil(estimator.warning_hold / gateway.config.period)

    def near_boundary(window: list[dict], a: int, b: int) -> bool:
        """True if levels a and b are adjacent and the offline index nears their boundary."""
        if abs(a - b) != 1:
            return False
        enter = thresholds[max(a, b) - 1]
        edges = (enter, enter - estimator.warning_hysteresis)
        return any(
            abs(abs(w["RolloverIndex"]) - edge) <= index_jitter for w in window for edge in edges
        )

    offline = list(run_frames(gateway, log))
    offline_state = [_decode(db, STATE_ID, r.frames[0].data) for r in offline]
    offline_warning = [_decode(db, WARNING_ID, r.frames[1].data) for r in offline]
    inputs = {(f.arbitration_id, f.is_extended_id) for f in log}
    arrivals = [f.timestamp for f in recorded if (f.arbitration_id, f.is_extended_id) in inputs]
    assert len(arrivals) == len(log), "the recording does not hold the whole log"
    t0, period = log[0].timestamp, gateway.config.period

    def step_of(t: float) -> int | None:
        """The offline step that had seen what the daemon had seen at recorded time t."""
        n = bisect.bisect_right(arrivals, t)
        if n == 0 or n == len(arrivals):
            return None
        return math.floor((log[n - 1].timestamp - t0) / period + 1e-9)

    misses: list[str] = []
    compared = after_gap = 0
    live_onsets: dict[int, int] = {}
    live_max = 0
    last_sent = {STATE_ID: -math.inf, WARNING_ID: -math.inf}
    gap_at = -math.inf
    for frame in recorded:
        if frame.is_extended_id or frame.arbitration_id not in (STATE_ID, WARNING_ID):
            continue
        if frame.timestamp - last_sent[frame.arbitration_id] > SKIP_GAP * period:
            gap_at = frame.timestamp
        last_sent[frame.arbitration_id] = frame.timestamp
        k = step_of(frame.timestamp)
        if k is None:
            continue
        lo_k, hi_k = max(0, k - REACH), min(len(offline), k + REACH + 1)
        values = _decode(db, frame.arbitration_id, frame.data)
        if frame.arbitration_id == WARNING_ID:
            window = offline_warning[lo_k:hi_k]
            level = values["WarningLevel"]
            live_max = max(live_max, level)
            for lv in range(1, level + 1):
                live_onsets.setdefault(lv, k)
            levels = {w["WarningLevel"] for w in window}
            history = offline_warning[max(0, lo_k - hold_steps) : hi_k]
            if level not in levels and not any(near_boundary(history, level, o) for o in levels):
                misses.append(f"step {k}: WarningLevel {level}, offline {sorted(levels)}")
        if frame.timestamp - gap_at < 1.2 * period:
            after_gap += frame.arbitration_id == STATE_ID
            continue
        if frame.arbitration_id == STATE_ID:
            compared += 1
            window, signals = offline_state[lo_k:hi_k], STATE_SIGNALS
        else:
            signals = WARNING_SIGNALS
        for name, jitter in signals.items():
            series = [w[name] for w in window]
            slack = jitter + max((abs(b - a) for a, b in itertools.pairwise(series)), default=0)
            lo, hi = min(series) - slack, max(series) + slack
            if not lo <= values[name] <= hi:
                misses.append(f"step {k}: {name} {values[name]:g} not in [{lo:g}, {hi:g}]")
    offline_levels = [w["WarningLevel"] for w in offline_warning]
    offline_onsets = {
        lv: next(k for k, x in enumerate(offline_levels) if x >= lv)
        for lv in range(1, max(offline_levels) + 1)
    }
    return Comparison(
        compared, misses, live_onsets, offline_onsets, live_max, max(offline_levels), after_gap
    )
