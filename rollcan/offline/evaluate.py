"""`rollcan evaluate`: estimates against the simulator's truth, per estimator and state.

Truth (SCENARIO.truth.csv, 100 Hz) is interpolated linearly onto the estimate times, which
share its clock, so any estimator lag shows as error. Errors are reported in the paper's
display units: roll deg, roll rate deg/s, v_y m/s, yaw rate deg/s.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rollcan.estimation.signals import WarningLevel

_DEG = 180.0 / math.pi

STATE_COLUMNS: dict[str, tuple[str, float, str, tuple[str, ...]]] = {
    # state: (truth column, display scale, unit, estimate columns)
    "roll": ("phi", _DEG, "deg", ("E1_phi", "E2_phi", "E3_phi", "E4_phi", "E5_phi", "phi")),
    "roll rate": ("p", _DEG, "deg/s", ("E1_p", "E2_p", "E3_p", "E4_p", "E5_p", "p")),
    "v_y": ("vy", 1.0, "m/s", ("E1_vy", "E3_vy", "vy_old", "vy_new", "E6_vy", "vy")),
    "yaw rate": ("r", _DEG, "deg/s", ("E1_r", "E3_r")),
}
"""What is compared. The column `phi` (`p`, `vy`) is the primary estimate."""


def read_columns(path: str | Path) -> dict[str, np.ndarray]:
    """A CSV file with a header row as {column: array}; non-numeric columns are skipped."""
    with Path(path).open(newline="") as f:
        reader = csv.reader(f)
        header = next(reader)
        rows = list(reader)
    columns: dict[str, np.ndarray] = {}
    for i, name in enumerate(header):
        try:
            columns[name] = np.array([float(row[i]) for row in rows])
        except ValueError:
            continue
    return columns


@dataclass(frozen=True, slots=True)
class ErrorFigure:
    """RMS and maximum absolute error of one estimate, in display units."""

    state: str
    estimate: str
    unit: str
    rms: float
    max: float
    truth_peak: float


@dataclass(frozen=True, slots=True)
class WarningFigures:
    """First time each level was reached, the first wheel lift, and the warning's lead."""

    first_level_t: dict[str, float | None]
    first_lift_t: float | None
    lead_warning: float | None
    """Seconds from the first level >= WARNING to the first wheel lift (positive = before)."""
    lead_critical: float | None
    max_level: str
    false_warnings: int
    """Entries into WARNING or above with no wheel lift within `lift_window` s after."""


@dataclass(frozen=True, slots=True)
class Evaluation:
    errors: list[ErrorFigure]
    warning: WarningFigures
    duration: float

    def figure(self, estimate: str) -> ErrorFigure:
        """The figure of one estimate column, e.g. 'E2_phi'."""
        return next(e for e in self.errors if e.estimate == estimate)


def evaluate(
    estimates_csv: str | Path,
    truth_csv: str | Path,
    skip: float = 0.0,
    lift_window: float = 1.0,
) -> Evaluation:
    """Compare estimates.csv with truth.csv; the first `skip` seconds are left out."""
    est = read_columns(estimates_csv)
    truth = read_columns(truth_csv)
    t = est["t"]
    keep = (t >= truth["t"][0] + skip) & (t <= truth["t"][-1])
    if not keep.any():
        raise ValueError(
            f"{estimates_csv} and {truth_csv} do not overlap in time "
            f"({t[0]:.2f}..{t[-1]:.2f} s vs {truth['t'][0]:.2f}..{truth['t'][-1]:.2f} s)"
        )
    errors = []
    for state, (truth_col, scale, unit, columns) in STATE_COLUMNS.items():
        reference = np.interp(t[keep], truth["t"], truth[truth_col]) * scale
        for column in columns:
            if column not in est:
                continue
            error = est[column][keep] * scale - reference
            errors.append(
                ErrorFigure(
                    state,
                    column,
                    unit,
                    float(np.sqrt(np.mean(error**2))),
                    float(np.max(np.abs(error))),
                    float(np.max(np.abs(reference))),
                )
            )
    return Evaluation(errors, _warning_figures(est, truth, lift_window), float(t[-1] - t[0]))


def _warning_figures(
    est: dict[str, np.ndarray], truth: dict[str, np.ndarray], lift_window: float
) -> WarningFigures:
    t, level = est["t"], est["warning_level"].astype(int)
    first = {}
    for wl in WarningLevel:
        if wl is WarningLevel.NONE:
            continue
        hits = np.flatnonzero(level >= wl)
        first[wl.name] = float(t[hits[0]]) if hits.size else None
    lifted = np.flatnonzero(truth.get("wheel_lift", np.zeros(1)) > 0)
    first_lift = float(truth["t"][lifted[0]]) if lifted.size else None
    lifts = truth["t"][lifted] if lifted.size else np.array([])

    def lead(name: str) -> float | None:
        if first_lift is None or first[name] is None:
            return None
        return first_lift - first[name]

    entries = np.flatnonzero(
        (level >= WarningLevel.WARNING) & (np.r_[0, level[:-1]] < WarningLevel.WARNING)
    )
    false = sum(1 for i in entries if not np.any((lifts >= t[i]) & (lifts <= t[i] + lift_window)))
    return WarningFigures(
        first_level_t=first,
        first_lift_t=first_lift,
        lead_warning=lead("WARNING"),
        lead_critical=lead("CRITICAL"),
        max_level=WarningLevel(int(level.max())).name if level.size else "NONE",
        false_warnings=false,
    )


def format_table(evaluation: Evaluation, title: str = "") -> str:
    """The evaluation as a Markdown table, then the warning figures."""
    lines = [f"### {title}", ""] if title else []
    lines += [
        "| state | estimate | RMS error | max error | truth peak |",
        "|---|---|---:|---:|---:|",
    ]
    for e in evaluation.errors:
        lines.append(
            f"| {e.state} ({e.unit}) | {e.estimate} | {e.rms:.3f} | {e.max:.3f} "
            f"| {e.truth_peak:.3f} |"
        )
    w = evaluation.warning

    def fmt(x: float | None) -> str:
        return "-" if x is None else f"{x:.2f} s"

    lines += [
        "",
        f"first wheel lift: {fmt(w.first_lift_t)}; "
        + ", ".join(f"first {k}: {fmt(v)}" for k, v in w.first_level_t.items()),
        f"lead of WARNING before lift: {fmt(w.lead_warning)}; of CRITICAL: "
        f"{fmt(w.lead_critical)}; highest level: {w.max_level}; "
        f"false warnings: {w.false_warnings}",
    ]
    return "\n".join(lines)
