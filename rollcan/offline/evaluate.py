"""`rollcan evaluate`: estimates against the simulator's truth, per estimator and state.

Truth (SCENARIO.truth.csv, 100 Hz) is interpolated linearly onto the estimate times, which
share its clock, so any estimator lag shows as error. Errors are reported in the paper's
display units: roll deg, roll rate deg/s, v_y m/s, yaw rate deg/s; the load-transfer ratio
LTR (-) against the truth's, (F_z,right - F_z,left) / (F_z,right + F_z,left) of the tyres.

Warnings are judged by the true load transfer (`unfounded_entries`, the one judge of every
study): an entry into a level is without cause when the true |LTR| stays below that
level's threshold for the whole of +/- `JUDGE_WINDOW` s around it and no wheel lifts
within `LIFT_WINDOW` s after it (a warning may lead the load transfer a little, and a
lift bears out any level).
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rollcan.estimation.config import EstimatorConfig
from rollcan.estimation.signals import WarningLevel

_DEG = 180.0 / math.pi

STATE_COLUMNS: dict[str, tuple[str, float, str, tuple[str, ...]]] = {
    # state: (truth column, display scale, unit, estimate columns)
    "roll": ("phi", _DEG, "deg", ("E1_phi", "E2_phi", "E3_phi", "E4_phi", "E5_phi", "phi")),
    "roll rate": ("p", _DEG, "deg/s", ("E1_p", "E2_p", "E3_p", "E4_p", "E5_p", "p")),
    "v_y": ("vy", 1.0, "m/s", ("E1_vy", "E3_vy", "vy_old", "vy_new", "E6_vy", "vy")),
    "yaw rate": ("r", _DEG, "deg/s", ("E1_r", "E3_r")),
    "v_x": ("vx", 1.0, "m/s", ("vx",)),
    "bank": ("bank", _DEG, "deg", ("bank",)),
    "grade": ("grade", _DEG, "deg", ("grade",)),
    "roll to gravity": ("phi_abs", _DEG, "deg", ("phi_abs",)),
}
"""What is compared. The column `phi` (`p`, `vy`) is the primary estimate."""

DEFAULT_SKIP = 1.0
"""s at the start left out of the figures by `rollcan evaluate` and the demo (the filters
start from zero), as by the paper's study (rollcan.studies.accuracy.SKIP)."""

JUDGE_WINDOW = 0.2
"""s either side of a level's entry in which the true LTR must reach the level."""
LIFT_WINDOW = 0.5
"""s after a level's entry in which a wheel lift bears it out too."""


def true_ltr(truth: dict[str, np.ndarray]) -> np.ndarray:
    """(F_z,right - F_z,left) / total of the truth's tyre normal forces (+ left turn)."""
    right = truth["fz_fr"] + truth["fz_rr"]
    left = truth["fz_fl"] + truth["fz_rl"]
    return (right - left) / (right + left)


ESTIMATES = ("estimates.csv", "estimates.parquet", "estimates.mcap")
"""The estimates files `rollcan replay` writes (`--estimates csv`, `parquet`, `mcap`)."""


def estimates_path(replay_dir: str | Path) -> Path:
    """The estimates file of a replay's output folder: the one its summary.json names,
    else the one of `ESTIMATES` that is there; FileNotFoundError naming them if none."""
    folder = Path(replay_dir)
    try:
        named = json.loads((folder / "summary.json").read_text())["estimates_file"]
    except (OSError, ValueError, KeyError, TypeError):
        named = None
    if isinstance(named, str) and named in ESTIMATES and (folder / named).is_file():
        return folder / named
    for name in ESTIMATES:
        if (folder / name).is_file():
            return folder / name
    raise FileNotFoundError(
        f"{folder}: no {' or '.join(ESTIMATES)} (the output folder of `rollcan replay`?)"
    )


def read_columns(path: str | Path) -> dict[str, np.ndarray]:
    """A CSV file with a header row, a Parquet table (`.parquet`) or an estimates.mcap's
    estimates channel (`.mcap`: rollcan.offline.estimates_mcap) as {column: array};
    non-numeric columns are skipped."""
    if Path(path).suffix == ".parquet":
        return _parquet_columns(Path(path))
    if Path(path).suffix == ".mcap":
        from rollcan.offline.estimates_mcap import read_columns as mcap_columns

        return mcap_columns(path)
    with Path(path).open(newline="") as f:
        reader = csv.reader(f)
        header = next(reader, None)
        if header is None:
            raise ValueError(f"{path}: empty, no header row")
        rows = list(reader)
    columns: dict[str, np.ndarray] = {}
    for i, name in enumerate(header):
        try:
            columns[name] = np.array([float(row[i]) for row in rows])
        except ValueError:
            continue
    return columns


def _parquet_columns(path: Path) -> dict[str, np.ndarray]:
    """A Parquet table's numeric columns as float arrays (pyarrow: the fleet extra)."""
    try:
        import pyarrow.parquet as pq
        import pyarrow.types as pat
    except ImportError:
        raise ValueError(
            f"{path}: reading Parquet needs pyarrow: pip install 'rollcan[fleet]'"
        ) from None
    table = pq.read_table(path)
    return {
        name: table.column(name).to_numpy().astype(np.float64)
        for name, kind in zip(table.column_names, table.schema.types, strict=True)
        if pat.is_integer(kind) or pat.is_floating(kind)
    }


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
    """Entries into any level that the truth does not bear out (module docs): levels
    without cause."""
    false_by_level: dict[str, int]
    """The entries without cause per level name."""
    entries_by_level: dict[str, int]
    """Every entry into each level (borne out = these less those without cause)."""
    steer_start_t: float | None = None
    """The start of the steering movement that led to the first lift (`steer_start`)."""

    @property
    def warning_after_steer(self) -> float | None:
        """Seconds from `steer_start_t` to the first WARNING (None: no lift or no WARNING)."""
        warning = self.first_level_t.get("WARNING")
        if self.steer_start_t is None or warning is None:
            return None
        return warning - self.steer_start_t


@dataclass(frozen=True, slots=True)
class LtrFigures:
    """Estimated against true load-transfer ratio: RMS error, the true peak |LTR|, and the
    estimate's error at the time of that peak (-)."""

    rms: float
    truth_peak: float
    error_at_peak: float


@dataclass(frozen=True, slots=True)
class Evaluation:
    errors: list[ErrorFigure]
    warning: WarningFigures
    duration: float
    ltr: LtrFigures | None = None
    """None when the estimates have no `ltr` column."""
    skip: float = 0.0
    """s at the start left out of the error figures."""

    def figure(self, estimate: str) -> ErrorFigure:
        """The figure of one estimate column, e.g. 'E2_phi'."""
        return next(e for e in self.errors if e.estimate == estimate)


_TRUTH_NEEDS = ("t", "vx", "vy", "r", "phi", "p")
MIN_OVERLAP = 0.5
"""Least share of the truth's time span the estimates must cover."""
MAX_VX_MISMATCH = (3.0, 0.15)
"""(m/s, share of the mean speed): estimated v_x further than the larger of the two (RMS)
from the truth's is another drive's. The reference scenarios against their own truth stay
below it (wheel speed leaves v_x by up to 1.8 m/s RMS when wheels lift or spin); drives at
other speeds or on other paths are far above it. Two runs of the same speed and length
(the fishhook and the j-turn) are told apart by their sidecars instead."""


def _sidecar(path: Path) -> dict | None:
    """The JSON sidecar `rollcan simulate` wrote beside a log or truth file, if any."""
    name = path.name
    for suffix in (".truth.csv", *(s for s in path.suffixes[::-1])):
        name = name.removesuffix(suffix)
    try:
        return json.loads((path.parent / f"{name}.json").read_text())
    except (OSError, ValueError):
        return None


def _run_sidecar(estimates_csv: Path) -> dict | None:
    """The sidecar of the log that a replay directory's summary.json names."""
    try:
        log = json.loads((estimates_csv.parent / "summary.json").read_text())["log"]
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return _sidecar(Path(log))


def check_pair(
    est: dict[str, np.ndarray], truth: dict[str, np.ndarray], est_path: object, truth_path: object
) -> None:
    """ValueError unless `truth` is a truth CSV of the drive `est` (estimates.csv) replayed.

    Catches an estimates.csv given as truth, a header-only file, and a run evaluated
    against another scenario's truth (time spans that barely overlap, or a v_x that is
    not the one the wheel speeds of the run gave).
    """
    missing = [c for c in _TRUTH_NEEDS if c not in truth]
    if missing or "E1_phi" in truth:
        what = "an estimates.csv" if "E1_phi" in truth else f"missing columns {missing}"
        raise ValueError(f"{truth_path}: not a truth CSV of `rollcan simulate` ({what})")
    if "t" not in est or "phi" not in est:
        raise ValueError(f"{est_path}: not the estimates of `rollcan replay`")
    for path, table in ((truth_path, truth), (est_path, est)):
        if len(table["t"]) < 2:
            raise ValueError(f"{path}: no data rows (header only?)")
    t, tt = est["t"], truth["t"]
    overlap = min(t[-1], tt[-1]) - max(t[0], tt[0])
    if overlap < MIN_OVERLAP * (tt[-1] - tt[0]):
        raise ValueError(
            f"{est_path} covers {t[0]:.2f}..{t[-1]:.2f} s, {truth_path} "
            f"{tt[0]:.2f}..{tt[-1]:.2f} s: too little overlap for the same drive"
        )
    keep = (t >= max(t[0], tt[0])) & (t <= min(t[-1], tt[-1]))
    if "vx" in est and keep.any():
        reference = np.interp(t[keep], tt, truth["vx"])
        rms = float(np.sqrt(np.mean((est["vx"][keep] - reference) ** 2)))
        absolute, share = MAX_VX_MISMATCH
        if not rms <= max(absolute, share * float(np.mean(np.abs(reference)))):
            raise ValueError(
                f"{est_path} is not a replay of the drive in {truth_path}: v_x differs by "
                f"{rms:.2f} m/s RMS (another scenario's truth?)"
            )
    ran, true = _run_sidecar(Path(str(est_path))), _sidecar(Path(str(truth_path)))
    if (
        ran
        and true
        and (ran.get("scenario"), ran.get("seed"))
        != (
            true.get("scenario"),
            true.get("seed"),
        )
    ):
        raise ValueError(
            f"{est_path} replays {ran.get('scenario')} (seed {ran.get('seed')}), {truth_path} "
            f"is the truth of {true.get('scenario')} (seed {true.get('seed')})"
        )


def evaluate(
    estimates_csv: str | Path,
    truth_csv: str | Path,
    skip: float = 0.0,
    config: EstimatorConfig | None = None,
) -> Evaluation:
    """Compare estimates.csv with truth.csv; the first `skip` seconds are left out.

    `config` gives the warning thresholds the run used (default: the defaults).
    """
    est = read_columns(estimates_csv)
    truth = read_columns(truth_csv)
    check_pair(est, truth, estimates_csv, truth_csv)
    t = est["t"]
    keep = (t >= truth["t"][0] + skip) & (t <= truth["t"][-1])
    if not keep.any():
        raise ValueError(
            f"{estimates_csv} and {truth_csv} do not overlap in time "
            f"({t[0]:.2f}..{t[-1]:.2f} s vs {truth['t'][0]:.2f}..{truth['t'][-1]:.2f} s)"
        )
    errors = []
    for state, (truth_col, scale, unit, columns) in STATE_COLUMNS.items():
        if truth_col not in truth:
            continue  # a truth CSV of a level road written before roads tilted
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
    ltr = None
    if "ltr" in est:
        reference = np.interp(t[keep], truth["t"], true_ltr(truth))
        error = est["ltr"][keep] - reference
        peak = int(np.argmax(np.abs(reference)))
        ltr = LtrFigures(
            float(np.sqrt(np.mean(error**2))), float(abs(reference[peak])), float(error[peak])
        )
    warning = _warning_figures(est, truth, config or EstimatorConfig())
    return Evaluation(errors, warning, float(t[-1] - t[0]), ltr, skip)


def _entries(level: np.ndarray, wl: WarningLevel) -> np.ndarray:
    """Indices of the steps at which `level` enters `wl` (or above) from below it."""
    return np.flatnonzero((level >= wl) & (np.r_[0, level[:-1]] < wl))


def unfounded_entries(
    est: dict[str, np.ndarray], truth: dict[str, np.ndarray], config: EstimatorConfig
) -> dict[str, int]:
    """Entries into each level (CAUTION, WARNING, CRITICAL) that the truth does not bear
    out: the true |LTR| below the level's threshold within +/- `JUDGE_WINDOW` s, and no
    wheel lift within `LIFT_WINDOW` s after."""
    t, level = est["t"], est["warning_level"].astype(int)
    thresholds = {
        WarningLevel.CAUTION: config.ltr_caution,
        WarningLevel.WARNING: config.ltr_warning,
        WarningLevel.CRITICAL: config.ltr_critical,
    }
    ltr_t, ltr = truth["t"], np.abs(true_ltr(truth))
    lifts = ltr_t[truth.get("wheel_lift", np.zeros(ltr_t.shape)) > 0]
    out = {}
    for wl, threshold in thresholds.items():
        entries = _entries(level, wl)
        out[wl.name] = sum(
            1
            for i in entries
            if not np.any(ltr[np.abs(ltr_t - t[i]) <= JUDGE_WINDOW + 1e-9] >= threshold)
            and not np.any((lifts >= t[i] - 1e-9) & (lifts <= t[i] + LIFT_WINDOW + 1e-9))
        )
    return out


STEER_MOVING = 0.02
"""rad/s of road-wheel angle: the truth's steering moves faster than this in a steer."""


def steer_start(truth: dict[str, np.ndarray], before: float) -> float | None:
    """The start (s) of the last steering movement begun before `before` s: the latest time
    at which the road-wheel angle began to move (faster than STEER_MOVING) in one sense,
    from rest or from the other sense. None if it never moved."""
    t, delta = truth["t"], truth["delta_f"]
    rate = np.gradient(delta, t)
    sense = np.where(rate > STEER_MOVING, 1, np.where(rate < -STEER_MOVING, -1, 0))
    begins = np.flatnonzero((sense != 0) & (sense != np.r_[0, sense[:-1]]) & (t <= before))
    return float(t[begins[-1]]) if begins.size else None


def _warning_figures(
    est: dict[str, np.ndarray], truth: dict[str, np.ndarray], config: EstimatorConfig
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

    def lead(name: str) -> float | None:
        level_t = first[name]
        if first_lift is None or level_t is None:
            return None
        return first_lift - level_t

    false_by_level = unfounded_entries(est, truth, config)
    levels = [wl for wl in WarningLevel if wl is not WarningLevel.NONE]
    entered = {wl.name: len(_entries(level, wl)) for wl in levels}
    return WarningFigures(
        first_level_t=first,
        first_lift_t=first_lift,
        lead_warning=lead("WARNING"),
        lead_critical=lead("CRITICAL"),
        max_level=WarningLevel(int(level.max())).name if level.size else "NONE",
        false_warnings=sum(false_by_level.values()),
        false_by_level=false_by_level,
        entries_by_level=entered,
        steer_start_t=None if first_lift is None else steer_start(truth, first_lift),
    )


def format_table(evaluation: Evaluation, title: str = "") -> str:
    """The evaluation as a Markdown table, then the warning figures."""
    lines = [f"### {title}", ""] if title else []
    lines += [
        f"errors from {evaluation.skip:g} s after the truth's start (the first "
        f"{evaluation.skip:g} s left out) to the end, {evaluation.duration:.1f} s of estimates",
        "",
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
        f"first wheel lift: {fmt(w.first_lift_t)} (steering from {fmt(w.steer_start_t)}); "
        + ", ".join(f"first {k}: {fmt(v)}" for k, v in w.first_level_t.items()),
        f"lead of WARNING before lift: {fmt(w.lead_warning)}; of CRITICAL: "
        f"{fmt(w.lead_critical)}; highest level: {w.max_level}; "
        f"levels without cause (by the true LTR): {w.false_warnings} of "
        f"{sum(w.entries_by_level.values())} entered",
    ]
    if evaluation.ltr is not None:
        ltr = evaluation.ltr
        lines.append(
            f"LTR against the true load transfer: RMS error {ltr.rms:.3f}, true peak "
            f"{ltr.truth_peak:.3f}, error at the peak {ltr.error_at_peak:+.3f}"
        )
    return "\n".join(lines)
