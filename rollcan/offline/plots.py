"""Figures on our data: each estimate against truth (`plot_run`, the paper's panels) and
what rollcan sends (`plot_primary`).

plot_run's panels: speed and lateral acceleration; v_y and r of E1; roll of E1 vs E2 and
of E3 vs E4; roll rate of E3 vs E4; v_y by the old integration vs the new method. Needs
the `plots` extra (matplotlib); the Agg backend is used, so no display is needed.
"""

from __future__ import annotations

import io
import math
from pathlib import Path
from typing import Any

from rollcan.files import write_atomic
from rollcan.offline.evaluate import read_columns

_DEG = 180.0 / math.pi


def plot_run(
    estimates_csv: str | Path, truth_csv: str | Path, out_png: str | Path, title: str
) -> Path:
    """Write the figure panels for one replay against its truth; returns the PNG path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    est, truth = read_columns(estimates_csv), read_columns(truth_csv)
    te, tt = est["t"], truth["t"]
    fig, axes = plt.subplots(3, 2, figsize=(12, 10), sharex=True)
    fig.suptitle(title)

    def panel(ax, ylabel, truth_col, scale, series):
        ax.plot(tt, truth[truth_col] * scale, "k-", lw=2, label="truth")
        for column, style in series:
            if column in est:
                ax.plot(te, est[column] * scale, style, lw=1.2, label=column)
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)

    ax = axes[0, 0]
    ax.plot(tt, truth["vx"], "k-", lw=2, label="v_x truth (m/s)")
    ax.plot(te, est["vx"], "C0-", lw=1, label="v_x filtered (m/s)")
    ax.plot(tt, truth["ay"], "C3-", lw=1.5, label="a_y truth (m/s^2)")
    ax.set_ylabel("speed, lateral acc.")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    panel(axes[0, 1], "E1: v_y (m/s)", "vy", 1.0, [("E1_vy", "C1-")])
    ax_r = axes[0, 1].twinx()
    ax_r.plot(tt, truth["r"] * _DEG, "k:", lw=1, label="r truth (deg/s)")
    ax_r.plot(te, est["E1_r"] * _DEG, "C2:", lw=1, label="E1_r (deg/s)")
    ax_r.legend(loc="lower right", fontsize=8)
    panel(axes[1, 0], "roll (deg)", "phi", _DEG, [("E1_phi", "C1-"), ("E2_phi", "C0--")])
    panel(axes[1, 1], "roll (deg)", "phi", _DEG, [("E3_phi", "C1-"), ("E4_phi", "C0--")])
    panel(axes[2, 0], "roll rate (deg/s)", "p", _DEG, [("E3_p", "C1-"), ("E4_p", "C0--")])
    panel(axes[2, 1], "v_y (m/s)", "vy", 1.0, [("vy_old", "C1-"), ("vy_new", "C0--")])
    for ax in axes[-1]:
        ax.set_xlabel("t (s)")
    return save_figure(fig, out_png)


def plot_primary(
    estimates_csv: str | Path, truth_csv: str | Path, out_png: str | Path, title: str
) -> Path:
    """What rollcan sends against truth: the primary roll, roll rate and v_y (with E5, E6
    and the paper's E4 and new method beside them), the LTR against the tyres' true load
    transfer, the rollover index and the warning level. Returns the PNG path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from rollcan.offline.evaluate import true_ltr

    est, truth = read_columns(estimates_csv), read_columns(truth_csv)
    te, tt = est["t"], truth["t"]
    fig, axes = plt.subplots(4, 1, figsize=(11, 12), sharex=True)
    fig.suptitle(title)
    panels = (
        ("roll (deg)", "phi", _DEG, (("phi", "C0-"), ("E5_phi", "C1--"), ("E4_phi", "C2:"))),
        ("roll rate (deg/s)", "p", _DEG, (("p", "C0-"), ("E5_p", "C1--"), ("E4_p", "C2:"))),
        ("v_y (m/s)", "vy", 1.0, (("vy", "C0-"), ("E6_vy", "C1--"), ("vy_new", "C2:"))),
    )
    for ax, (ylabel, truth_col, scale, series) in zip(axes, panels, strict=False):
        ax.plot(tt, truth[truth_col] * scale, "k-", lw=2, label="truth")
        for column, style in series:
            label = f"{column} (primary)" if column == truth_col else column
            ax.plot(te, est[column] * scale, style, lw=1.2, label=label)
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    ax = axes[3]
    ax.plot(tt, true_ltr(truth), "k-", lw=2, label="LTR truth (tyre forces)")
    ax.plot(te, est["ltr"], "C0-", lw=1.2, label="LTR estimated")
    ax.plot(te, est["rollover_index"], "C1--", lw=1, label="rollover index")
    ax.set_ylabel("load transfer (-)")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper left", fontsize=8)
    levels = ax.twinx()
    levels.step(te, est["warning_level"], "C3-", where="post", lw=1, label="warning level")
    levels.set_ylim(-0.2, 3.5)
    levels.set_yticks([0, 1, 2, 3], ["NONE", "CAUTION", "WARNING", "CRITICAL"], fontsize=8)
    levels.legend(loc="lower right", fontsize=8)
    ax.set_xlabel("t (s)")
    return save_figure(fig, out_png)


def save_figure(fig: Any, out_png: str | Path) -> Path:
    """Lay out `fig`, write it to `out_png` (its folder made; atomically) and close it; the
    PNG path."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    out_png = Path(out_png)
    out_png.parent.mkdir(parents=True, exist_ok=True)
    png = io.BytesIO()
    fig.savefig(png, format="png", dpi=90)  # atomic: into memory
    plt.close(fig)
    write_atomic(out_png, png.getvalue())
    return out_png
