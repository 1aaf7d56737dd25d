"""Each input's supply: mapped or not, frames found, period, staleness, rejections; and
the biases that a drive measures directly (roll rate, lateral acceleration)."""

from __future__ import annotations

import math

import numpy as np

from rollcan.gateway.config import GatewayConfig
from rollcan.offline.commission.findings import Correction, Finding, Status, bias_finding
from rollcan.offline.commission.fits import EFFECTIVE
from rollcan.offline.commission.grid import STEP, Grid
from rollcan.offline.commission.relations import Relation
from rollcan.offline.commission.series import DecodedDrive

PERIOD_TOLERANCE = 0.2
"""A message whose median interval is more than 20 % off its inputs' period is a finding."""
STALE_LIMIT = 0.01
"""Share of the drive an input may be stale (or invalid) without a finding."""
REJECT_LIMIT = 0.001
"""Share of a message's frames or an input's values that may be rejected."""
ROLL_BIAS_LIMIT = math.radians(0.5)
AY_BIAS_LIMIT = 0.5
"""m/s^2 (about 3 deg of road cross slope, which an average over a drive does not hold)."""


def supply(drive: DecodedDrive, grid: Grid, config: GatewayConfig) -> list[Finding]:
    """Missing inputs, each message's period, stale shares and rejections by reason."""
    out: list[Finding] = []
    by_message: dict[str, list] = {}
    for m in config.inputs:
        by_message.setdefault(m.message, []).append(m)
    for message, maps in sorted(by_message.items()):
        names = tuple(m.name for m in maps)
        t = drive.arrivals.get(message, np.zeros(0))
        if t.size < 2:
            out.append(
                Finding(
                    f"{message}.frames",
                    names,
                    Status.PROBLEM,
                    f"{message}: {t.size} good frame(s) in the log: {', '.join(names)} missing",
                    {"frames": int(t.size)},
                    "high",
                )
            )
            continue
        gaps = np.diff(t)
        period = float(np.median(gaps))
        configured = maps[0].period
        ev = {
            "measured_period": period,
            "configured_period": configured,
            "p99_interval": float(np.percentile(gaps, 99)),
            "frames": int(t.size),
        }
        ratio = period / configured
        if abs(ratio - 1) > PERIOD_TOLERANCE:
            why = (
                f"{message}: median interval {period * 1e3:.1f} ms over {t.size} frames, "
                f"configured {configured * 1e3:.1f} ms"
            )
            fixes = tuple(Correction(n, period=round(period, 4), why=why) for n in names)
            out.append(Finding(f"{message}.period", names, Status.PROBLEM, why, ev, "high", fixes))
        else:
            out.append(
                Finding(
                    f"{message}.period",
                    names,
                    Status.OK,
                    f"{message}: {period * 1e3:.1f} ms (configured {configured * 1e3:.1f} ms)",
                    ev,
                    "high",
                )
            )
    span = slice(0, grid.n)
    for m in config.inputs:
        usable = grid.usable.get(m.name)
        share = 1.0 - float(np.mean(usable[span])) if usable is not None else 1.0
        ev = {"stale_or_invalid_share": share, "went_stale": drive.counts.went_stale[m.name]}
        status = Status.PROBLEM if share > STALE_LIMIT else Status.OK
        out.append(
            Finding(
                f"{m.name}.fresh",
                (m.name,),
                status,
                f"{m.name}: stale or invalid {100 * share:.2f} % of the drive "
                f"(timeout {m.timeout * 1e3:.0f} ms)",
                ev,
                "high",
            )
        )
    counts = drive.counts
    frames = max(counts.received - counts.ignored, 1)
    for reason, n in sorted(counts.rejected.items()):
        status = Status.PROBLEM if n / frames > REJECT_LIMIT else Status.OK
        out.append(
            Finding(
                f"rejected.{reason}",
                (),
                status,
                f"{n} frame(s) rejected for {reason} ({100 * n / frames:.2f} % of "
                "the mapped frames)",
                {"frames": n, "share": n / frames},
                "high",
            )
        )
    for (name, reason), n in sorted(counts.signal_rejected.items()):
        values = max(drive.series[name].n, 1)
        status = Status.PROBLEM if n / values > REJECT_LIMIT else Status.OK
        out.append(
            Finding(
                f"{name}.rejected.{reason}",
                (name,),
                status,
                f"{name}: {n} value(s) rejected for {reason} ({100 * n / values:.2f} %)",
                {"values": n, "share": n / values},
                "high",
            )
        )
    return out


def biases(grid: Grid, rels: dict[str, Relation]) -> list[Finding]:
    """The roll gyro's bias (its mean: a roll angle does not drift) and the lateral
    accelerometer's (the `lat` relation's intercept)."""
    out: list[Finding] = []
    if "roll_rate" in grid.raw and grid.usable["roll_rate"].any():
        p = grid.raw["roll_rate"][grid.usable["roll_rate"]]
        bias = float(np.mean(p))
        se = float(np.std(p)) / math.sqrt(max(p.size / EFFECTIVE, 1.0))
        seconds = p.size * STEP
        text = (
            f"roll_rate bias {math.degrees(bias):.3f} +- {math.degrees(se):.2g} deg/s "
            f"(its mean over {seconds:.0f} s)"
        )
        ev = {"bias": bias, "bias_se": se, "seconds": seconds}
        out.append(bias_finding("roll_rate", bias, se, ROLL_BIAS_LIMIT, seconds, text, ev))
    lat = rels.get("lat")
    if lat is not None and lat.usable and lat.fit is not None:
        b, se = lat.fit.coef[1], lat.fit.se[1]
        text = (
            f"ay_m bias {b:.3f} +- {se:.2g} m/s^2 (a_y,m against v_x r, intercept, "
            f"{lat.fit.seconds:.0f} s; a road's cross slope reads the same)"
        )
        ev = lat.fit.evidence(("slope", "bias"))
        out.append(bias_finding("ay_m", b, se, AY_BIAS_LIMIT, lat.fit.seconds, text, ev))
    return out
