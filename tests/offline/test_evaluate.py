"""evaluate: errors against truth, the LTR against the tyres' load transfer, and warnings
judged by the true LTR."""

import csv

import numpy as np
import pytest

from rollcan.estimation.config import EstimatorConfig
from rollcan.offline.evaluate import evaluate, true_ltr
from rollcan.sim.truth import TRUTH_COLUMNS

DT = 0.01


def _write(path, columns: dict[str, np.ndarray]) -> None:
    with path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(columns)
        writer.writerows(zip(*columns.values(), strict=True))


def _truth(path, ltr: np.ndarray) -> None:
    """A truth CSV whose tyre forces give `ltr` (every other state zero)."""
    n = len(ltr)
    columns = {name: np.zeros(n) for name in TRUTH_COLUMNS}
    columns["t"] = np.arange(n) * DT
    total = 4000.0
    right, left = total * (1 + ltr) / 2, total * (1 - ltr) / 2
    columns["fz_fr"] = columns["fz_rr"] = right / 2
    columns["fz_fl"] = columns["fz_rl"] = left / 2
    _write(path, columns)


def _estimates(path, level: np.ndarray, ltr: np.ndarray) -> None:
    n = len(level)
    columns = {"t": np.arange(n) * DT, "phi": np.zeros(n), "ltr": ltr, "warning_level": level}
    _write(path, columns)


def test_true_ltr_is_right_minus_left_over_the_total():
    truth = {"fz_fl": 100.0, "fz_rl": 300.0, "fz_fr": 500.0, "fz_rr": 100.0}
    assert true_ltr({k: np.array([v]) for k, v in truth.items()})[0] == pytest.approx(0.2)


def test_a_level_is_without_cause_only_where_the_true_ltr_never_reaches_it(tmp_path):
    config = EstimatorConfig()
    n = 300
    true = np.zeros(n)
    true[100:120] = 0.96  # reaches CRITICAL's threshold (0.95): borne out
    true[200:220] = 0.90  # WARNING's (0.8) but not CRITICAL's
    level = np.zeros(n, dtype=int)
    level[85:125] = 3  # entered 0.15 s early: within the 0.2 s window
    level[195:230] = 3  # CRITICAL where the tyres never pass 0.90: without cause
    _truth(tmp_path / "truth.csv", true)
    _estimates(tmp_path / "est.csv", level, true + 0.01)
    evaluation = evaluate(tmp_path / "est.csv", tmp_path / "truth.csv", config=config)
    w = evaluation.warning
    assert w.false_by_level == {"CAUTION": 0, "WARNING": 0, "CRITICAL": 1}
    assert w.false_warnings == 1
    assert evaluation.ltr.rms == pytest.approx(0.01, rel=1e-6)
    assert evaluation.ltr.truth_peak == pytest.approx(0.96)
    # entered 0.3 s before the tyres get there: outside the window, without cause too
    level[:] = 0
    level[70:125] = 3
    _estimates(tmp_path / "est.csv", level, true)
    warnings = evaluate(tmp_path / "est.csv", tmp_path / "truth.csv", config=config).warning
    assert warnings.false_by_level["CRITICAL"] == 1
    # the threshold less the hysteresis is not enough: 0.90 does not bear out CRITICAL
    true[100:120] = 0.90
    level[:] = 0
    level[95:125] = 3
    _truth(tmp_path / "truth.csv", true)
    _estimates(tmp_path / "est.csv", level, true)
    warnings = evaluate(tmp_path / "est.csv", tmp_path / "truth.csv", config=config).warning
    assert warnings.false_by_level == {"CAUTION": 0, "WARNING": 0, "CRITICAL": 1}


def test_a_wheel_lifting_within_half_a_second_bears_out_any_level(tmp_path):
    config = EstimatorConfig()
    n = 300
    true = np.full(n, 0.5)  # the tyres' load transfer never nears a level here
    level = np.zeros(n, dtype=int)
    level[100:150] = 3
    # a wheel up for 50 ms from 0.45 s after the entry, from 0.55 s after, or before it
    for lift_at, unfounded in ((145, 0), (155, 3), (90, 3)):
        _truth(tmp_path / "truth.csv", true)
        with (tmp_path / "truth.csv").open() as f:
            rows = list(csv.reader(f))
        column = rows[0].index("wheel_lift")
        for row in rows[1 + lift_at : 6 + lift_at]:
            row[column] = "1"
        with (tmp_path / "truth.csv").open("w", newline="") as f:
            csv.writer(f).writerows(rows)
        _estimates(tmp_path / "est.csv", level, true)
        w = evaluate(tmp_path / "est.csv", tmp_path / "truth.csv", config=config).warning
        assert w.false_warnings == unfounded, lift_at
