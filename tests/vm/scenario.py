"""The replayed scenario, slowed down for the emulated guest, and the config to match.

The simulator's fishhook sends about 350 frames/s. Python in the emulated guest runs
tens of times slower than on the host, and at that rate canplayer, candump and the daemon
saturate its one CPU: the daemon's socket overflows and it (rightly) rejects the gaps as
counter errors; a log slowed only a few times still saturates it when the host is busy.
So the log is replayed SLOWDOWN times slower (every timestamp stretched: about 45
frames/s), and the daemon gets a mapping whose message periods (and so staleness
timeouts) are stretched the same way.
The offline replay runs over the same slowed log with the same config.
"""

from __future__ import annotations

from pathlib import Path

import cantools

from rollcan.gateway.config import project_dbc_path, project_mapping_tables

SLOWDOWN = 8.0


def write_slowed_log(source: Path, target: Path, factor: float = SLOWDOWN) -> Path:
    """Copy a candump -L log with every timestamp t0 + (t - t0) * factor."""
    lines = []
    t0 = None
    for line in source.read_text().splitlines():
        if not line.strip():
            continue
        stamp, rest = line.split(None, 1)
        t = float(stamp.strip("()"))
        t0 = t if t0 is None else t0
        lines.append(f"({t0 + (t - t0) * factor:.6f}) {rest}")
    target.write_text("\n".join(lines) + "\n")
    return target


def _toml_value(value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(value)
    return '"' + str(value).replace("\\", "\\\\").replace('"', '\\"') + '"'


def write_gateway_config(
    path: Path,
    rate_hz: float,
    health_interval: float,
    factor: float = SLOWDOWN,
    stats_file: Path | None = None,
) -> Path:
    """A gateway TOML: the built-in mapping with every message period times `factor`.

    stats_file: where the daemon writes its stats (default: stats.json beside `path`).
    """
    db = cantools.database.load_file(str(project_dbc_path()))
    stats = stats_file or path.with_name("stats.json")
    lines = [f"rate_hz = {rate_hz!r}", f"health_interval = {health_interval!r}"]
    lines += [f"stats_file = {_toml_value(stats)}", ""]
    for name, table in sorted(project_mapping_tables().items()):
        message = db.get_message_by_name(table["message"])
        assert message.cycle_time, f"{message.name} has no GenMsgCycleTime"
        table = {**table, "period": message.cycle_time / 1000.0 * factor}
        lines.append(f"[inputs.{name}]")
        lines += [f"{key} = {_toml_value(value)}" for key, value in table.items()]
        lines.append("")
    path.write_text("\n".join(lines))
    return path
