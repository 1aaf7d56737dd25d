"""`rollcan commission --plot DIR`: each relation of the drive as mapped, a scatter of its
two sides with the fitted line (the `plots` extra; the Agg backend, no display)."""

from __future__ import annotations

import io
import math
from pathlib import Path

import numpy as np

from rollcan.files import write_atomic
from rollcan.gateway.config import GatewayConfig
from rollcan.offline.commission import kinematics
from rollcan.offline.commission.grid import STEP, make_grid
from rollcan.offline.commission.relations import WHAT, moving, relations, speed
from rollcan.offline.commission.series import read_drive

_POINTS = 4000
"""Points drawn per panel at most (every k-th step)."""


def plot_report(log: str | Path, config: GatewayConfig, out_dir: Path) -> list[Path]:
    """Write DIR/commission.png; returns the paths written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    grid = make_grid(read_drive(log, config), config.inputs)
    rels = relations(grid, config.vehicle, physical=False)
    s, v = grid.smooth, speed(grid)
    mov = moving(grid, v, physical=False)
    sides: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
    track = config.vehicle.track
    if "ay_m" in s and "yaw_rate" in s:
        sides["lat"] = (v * s["yaw_rate"], s["ay_m"], mov)
    if {"yaw_rate", "wheel_rl", "wheel_rr", "wheel_fl", "wheel_fr"} <= set(s):
        sides["yaw_rear"] = ((s["wheel_rr"] - s["wheel_rl"]) / track, s["yaw_rate"], mov)
        sides["yaw_front"] = ((s["wheel_fr"] - s["wheel_fl"]) / track, s["yaw_rate"], mov)
    if "ax_m" in s:
        sides["long"] = (s["ax_m"], np.gradient(v, STEP), mov)
    if "roll_rate" in s and "ay_m" in s:
        model = kinematics.roll_rate_from_ay(config.vehicle, s["ay_m"], STEP)
        sides["roll"] = (model, s["roll_rate"], np.ones(grid.n, dtype=bool))
    if "delta_f" in s and "yaw_rate" in s:
        model = kinematics.yaw_from_steering(config.vehicle, s["delta_f"], v, STEP)
        sides["steer"] = (model, s["yaw_rate"], mov)
    cols = 3
    rows = max(1, math.ceil(len(sides) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(5 * cols, 4.2 * rows), squeeze=False)
    for ax, (name, (x, y, mask)) in zip(axes.flat, sides.items(), strict=False):
        sel = np.flatnonzero(mask & np.isfinite(x) & np.isfinite(y))
        sel = sel[:: max(1, sel.size // _POINTS)]
        ax.plot(x[sel], y[sel], ".", ms=2, alpha=0.5)
        rel = rels.get(name)
        if rel is not None and rel.fit is not None and sel.size:
            xs = np.linspace(float(np.min(x[sel])), float(np.max(x[sel])), 2)
            ax.plot(
                xs,
                rel.line()[0] * xs + rel.line()[1],
                "r-",
                label=f"slope {rel.slope:.3g}, corr {rel.fit.corr:.3f}",
            )
            ax.legend(loc="upper left", fontsize=8)
        title = WHAT.get(name, "r against the single-track model's from delta_f")
        ax.set_title(title, fontsize=9)
        ax.grid(True, alpha=0.3)
    for ax in list(axes.flat)[len(sides) :]:
        ax.set_visible(False)
    fig.suptitle(f"{Path(log).name}: the relations as mapped by {config.source}")
    fig.tight_layout()
    png = io.BytesIO()
    fig.savefig(png, format="png", dpi=80)  # atomic: into memory
    plt.close(fig)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / "commission.png"
    write_atomic(path, png.getvalue())
    return [path]
