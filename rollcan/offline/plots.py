"""The paper's figures on our data: one PNG per manoeuvre, each estimate against truth.

Panels: speed and lateral acceleration; v_y and r of E1; roll of E1 vs E2 and of E3 vs E4;
roll rate of E3 vs E4; v_y by the old integration vs the new method. Needs the `plots`
extra (matplotlib); the Agg backend is used, so no display is needed.
"""

from __future__ import annotations

import math
from pathlib import Path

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
    fig.tight_layout()
    out_png = Path(out_png)
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png, dpi=90)
    plt.close(fig)
    return out_png
