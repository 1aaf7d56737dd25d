"""The running daemon's counters and state, as a JSON stats file and Prometheus text.

`rollcan run` writes the stats file once when it starts, then every `STATS_INTERVAL` (1 s;
the health interval if that is shorter) and at every health line, and once when it stops
(`DaemonStats`): `rollcan status` shows counts at most a second old from the first second
on. It reads the file back (`read_stats`, `format_status`). By
default the file is `$RUNTIME_DIRECTORY/stats.json`, which systemd sets to /run/rollcan for
a unit with `RuntimeDirectory=rollcan`; a daemon started by hand writes it to the user's own
folder, `$XDG_RUNTIME_DIR/rollcan/stats.json`, or without XDG_RUNTIME_DIR (a container, su,
cron) `<tempdir>/rollcan-<uid>/stats.json` (made 0700, refused if someone else's); `rollcan
status` looks in the same places, then in /run/rollcan. The config's `stats_file` key names
another path (or `false`: none). `prometheus_file` adds the same figures in Prometheus' text
format, for node_exporter's textfile collector. Both are replaced atomically by
`rollcan.files.write_atomic` (a new temporary file in the same folder, then rename; never
written through a symlink), mode 0644 whatever the umask (the unit's is 0077): `rollcan
status` run by another user and node_exporter read them; nothing in them is secret. `rollcan
status` reads only a regular file under `STATS_MAX_BYTES`.

The JSON holds every field of `Counts` under "counts", whatever fields it gains: ints as
numbers, Counters as objects (signal rejections as {input: {reason: n}}).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import os
import tempfile
import time
from collections import Counter
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any

from rollcan import __version__
from rollcan.estimation.signals import INPUT_OF_FIELD, States, WarningLevel
from rollcan.files import private_dir, read_regular, write_atomic
from rollcan.gateway.counts import FRAME_REASONS, Counts
from rollcan.vehicle import ConfigError

log = logging.getLogger(__name__)

STATS_VERSION = 1
"""Schema version of the stats file; bumped when a key changes meaning or goes away."""

STATS_NAME = "stats.json"
DEFAULT_RUN_DIR = Path("/run/rollcan")
"""Where `rollcan status` looks without RUNTIME_DIRECTORY (the unit's RuntimeDirectory)."""

_RAD = 180.0 / math.pi

STATS_INTERVAL = 1.0
"""s between two writes of the stats file (between health lines too): a write is one
small JSON document replaced atomically, a fraction of a millisecond a second on tmpfs
(docs/gateway.md, the stats file)."""


def user_run_dir() -> Path:
    """This user's folder for a daemon started by hand: `$XDG_RUNTIME_DIR/rollcan`, else
    `<tempdir>/rollcan-<uid>` (tempfile.gettempdir(); no XDG_RUNTIME_DIR: a container,
    su, cron)."""
    xdg = os.environ.get("XDG_RUNTIME_DIR", "")
    if xdg and Path(xdg).is_absolute():
        return Path(xdg) / "rollcan"
    return Path(tempfile.gettempdir()) / f"rollcan-{os.getuid()}"


def default_stats_path() -> Path:
    """`$RUNTIME_DIRECTORY/stats.json` when systemd sets RUNTIME_DIRECTORY, else
    `user_run_dir()/stats.json`."""
    runtime = os.environ.get("RUNTIME_DIRECTORY", "").split(":")[0]
    return Path(runtime) / STATS_NAME if runtime else user_run_dir() / STATS_NAME


def status_paths() -> list[Path]:
    """The stats files `rollcan status` looks for, in order: the one the daemon writes by
    default here, then the systemd unit's (/run/rollcan/stats.json)."""
    first = default_stats_path()
    return [first] if first.parent == DEFAULT_RUN_DIR else [first, DEFAULT_RUN_DIR / STATS_NAME]


def status_path() -> Path:
    """The stats file `rollcan status` reads by default: the first of `status_paths()`
    that is there, else the first."""
    paths = status_paths()
    return next((p for p in paths if p.exists()), paths[0])


def paths_from_config(
    data: dict[str, Any], base_dir: Path, source: str
) -> tuple[Path | None, Path | None]:
    """(stats_file, prometheus_file) from a config document's top-level keys.

    stats_file: a path (relative to the config's folder), or false for none; absent:
    `default_stats_path()`. prometheus_file: a path, absent or false for none.
    """
    found: list[Path | None] = []
    for key, default in (("stats_file", default_stats_path()), ("prometheus_file", None)):
        value = data.get(key)
        if value is None:
            found.append(default)
        elif value is False:
            found.append(None)
        elif isinstance(value, str) and value:
            path = Path(value).expanduser()
            found.append(path if path.is_absolute() else base_dir / path)
        else:
            raise ConfigError(f"{source}: {key} = {value!r}: must be a file path or false")
    return found[0], found[1]


def counts_dict(counts: Counts) -> dict[str, Any]:
    """Every field of `counts` as JSON values (Counters as objects, sorted by key)."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(counts):
        value = getattr(counts, f.name)
        if isinstance(value, Counter):
            nested: dict[str, Any] = {}
            for key, n in sorted(value.items(), key=lambda kv: str(kv[0])):
                if isinstance(key, tuple):
                    nested.setdefault(str(key[0]), {})[str(key[1])] = n
                else:
                    nested[str(key)] = n
            out[f.name] = nested
        else:
            out[f.name] = value
    return out


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def states_dict(states: States, faults: int, bus_fault: bool) -> dict[str, Any]:
    """The primary outputs of one step, in SI units (rad, rad/s, m/s), as JSON values."""
    return {
        "phi": _finite(states.phi),
        "p": _finite(states.p),
        "vy": _finite(states.vy),
        "vx": _finite(states.vx),
        "phi_source": states.phi_source.name,
        "vy_source": states.vy_source.name,
        "valid": {
            "phi": states.phi_valid,
            "p": states.p_valid,
            "vy": states.vy_valid,
            "vx": states.vx_valid,
        },
        "ltr": _finite(states.ltr),
        "rollover_index": _finite(states.rollover_index),
        "time_to_rollover": _finite(states.time_to_rollover),
        "warning_level": WarningLevel(states.warning_level).name,
        "low_speed": states.low_speed,
        "faults": [name for name, flag in INPUT_OF_FIELD.items() if faults & int(flag)],
        "bus_fault": bus_fault,
    }


# --- Prometheus text format -----------------------------------------------------------

_LABELS = {
    "rejected": ("reason",),
    "signal_rejected": ("input", "reason"),
    "decoded_by_message": ("message",),
    "ignored_mux": ("message",),
    "counter_jumps": ("message",),
    "went_stale": ("input",),
    "clipped": ("signal",),
    "not_finite_out": ("signal",),
}
"""Label names of each Counter field of Counts; another Counter gets the label `key`."""


def _label(value: str) -> str:
    return value.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n")


def _rows(
    prefix: str, labels: tuple[str, ...], value: Any, got: tuple[str, ...] = ()
) -> Iterator[str]:
    if isinstance(value, dict):
        for key, inner in value.items():
            yield from _rows(prefix, labels, inner, (*got, str(key)))
        return
    names = labels if len(labels) == len(got) else tuple(f"key{i}" for i in range(len(got)))
    text = ",".join(f'{n}="{_label(v)}"' for n, v in zip(names, got, strict=True))
    yield f"{prefix}{{{text}}} {value}" if text else f"{prefix} {value}"


def _metric(name: str, kind: str, help_text: str, rows: Iterable[str]) -> list[str]:
    return [f"# HELP {name} {help_text}", f"# TYPE {name} {kind}", *rows]


def prometheus_text(stats: dict[str, Any]) -> str:
    """The stats in Prometheus' text exposition format (counters `rollcan_<field>_total`)."""
    lines: list[str] = []
    for field, value in stats["counts"].items():
        if field == "rejected":  # every reason, 0 included, so rate() sees the first one
            value = {**{str(r): 0 for r in FRAME_REASONS}, **value}
        name = f"rollcan_{field}_total"
        labels = _LABELS.get(field, ("key",))
        rows = list(_rows(name, labels, value))
        lines += _metric(name, "counter", f"rollcan Counts.{field} since start.", rows)
    bus = stats["bus"]
    info = (
        f'rollcan_info{{version="{_label(stats["rollcan"])}",'
        f'interface="{_label(str(bus["interface"]))}",channel="{_label(str(bus["channel"]))}"}} 1'
    )
    lines += _metric("rollcan_info", "gauge", "rollcan version and bus.", [info])
    gauges = [
        ("rollcan_up", "1 while running, 0 once stopped.", int(stats["state"] != "stopped")),
        ("rollcan_bus_up", "1 while the bus is open.", int(bus["up"])),
        ("rollcan_start_time_seconds", "Daemon start, Unix time.", stats["started"]),
        ("rollcan_stats_time_seconds", "When this was written, Unix time.", stats["time"]),
    ]
    for name, help_text, v in gauges:
        lines += _metric(name, "gauge", help_text, [f"{name} {v}"])
    stale = set(stats["stale"])
    rows = [f'rollcan_input_stale{{input="{n}"}} {int(n in stale)}' for n in stats["inputs"]]
    lines += _metric("rollcan_input_stale", "gauge", "1 if the mapped input is stale.", rows)
    last = stats.get("last_step")
    if last is not None:
        level = WarningLevel[last["warning_level"]].value
        for name, help_text, v in (
            ("rollcan_warning_level", "Warning level 0-3 at the last step.", level),
            ("rollcan_roll_angle_radians", "Roll angle, + right side down.", last["phi"]),
            ("rollcan_roll_rate_radians_per_second", "Roll rate.", last["p"]),
            ("rollcan_lateral_velocity_meters_per_second", "Lateral velocity.", last["vy"]),
            ("rollcan_rollover_index", "Signed rollover index.", last["rollover_index"]),
        ):
            shown = "NaN" if v is None else v
            lines += _metric(name, "gauge", help_text, [f"{name} {shown}"])
    return "\n".join(lines) + "\n"


# --- the daemon's writer --------------------------------------------------------------


class DaemonStats:
    """Builds and writes the stats of one running daemon (a no-op without any file)."""

    def __init__(
        self,
        stats_file: Path | None,
        prometheus_file: Path | None = None,
        *,
        source: str = "",
        interface: str = "",
        channel: str | int = "",
        rate_hz: float = 0.0,
        health_interval: float = 0.0,
        inputs: Iterable[str] = (),
    ) -> None:
        self.stats_file = stats_file
        self.prometheus_file = prometheus_file
        own = user_run_dir()
        self._own_dir = own if stats_file is not None and stats_file.parent == own else None
        """The user's folder (made on the first write) when the stats file is its default."""
        self.started = time.time()
        self.writes = 0
        self._failed: set[Path] = set()
        self.interval = (
            min(STATS_INTERVAL, health_interval) if health_interval > 0 else (STATS_INTERVAL)
        )
        """s between the daemon's writes of the file."""
        self._fixed = {
            "config": source,
            "rate_hz": rate_hz,
            "health_interval": health_interval,
            "stats_interval": self.interval,
            "inputs": list(inputs),
        }
        self._bus = {"interface": interface, "channel": channel}

    def build(
        self,
        state: str,
        counts: Counts,
        before: Counts,
        interval: float,
        uptime: float,
        *,
        stale: list[str],
        bus_up: bool,
        last_step: dict[str, Any] | None = None,
        drains_capped: int = 0,
    ) -> dict[str, Any]:
        """The stats as a JSON-ready dict; rates per s over the last `interval` s."""
        span = max(interval, 1e-9)
        return {
            "version": STATS_VERSION,
            "rollcan": __version__,
            "pid": os.getpid(),
            "state": state,
            "time": time.time(),
            "started": self.started,
            "uptime": uptime,
            "writes": self.writes + 1,
            **self._fixed,
            "bus": {**self._bus, "up": bus_up},
            "interval": interval,
            "rates": {
                "rx": (counts.received - before.received) / span,
                "tx": (counts.sent - before.sent) / span,
                "steps": (counts.steps - before.steps) / span,
            },
            "counts": counts_dict(counts),
            "drains_capped": drains_capped,
            "stale": stale,
            "last_step": last_step,
        }

    def write(self, stats: dict[str, Any]) -> None:
        """Write the files; a failure is logged once per file and never raised."""
        self.writes = stats["writes"]
        renders: tuple[tuple[Path | None, Callable[[], str]], ...] = (
            (self.stats_file, lambda: json.dumps(stats, indent=1) + "\n"),
            (self.prometheus_file, lambda: prometheus_text(stats)),
        )
        for path, render in renders:
            if path is None:
                continue
            try:
                if self._own_dir is not None and path.parent == self._own_dir:
                    private_dir(self._own_dir)
                write_atomic(path, render())
                self._failed.discard(path)
            except OSError as exc:
                if path not in self._failed:
                    log.warning("stats: cannot write %s: %s", path, exc)
                    self._failed.add(path)


def stop_summary(stats: dict[str, Any]) -> str:
    """One log line at stop: totals since start."""
    c = stats["counts"]
    rejected = sum(c["rejected"].values())
    return (
        f"stopped after {stats['uptime']:.1f} s: {c['received']} frames received "
        f"({c['decoded']} decoded, {c['ignored']} ignored, {rejected} rejected"
        f"{' ' + _pairs(c['rejected']) if rejected else ''}), {c['steps']} steps, "
        f"{c['overruns']} overruns, {c['sent']} frames sent, {c['send_errors']} send errors, "
        f"{c['bus_errors']} bus errors, {c['bus_reopens']} reopens"
    )


# --- `rollcan status` -----------------------------------------------------------------


STATS_MAX_BYTES = 4 << 20
"""The largest stats file `rollcan status` reads: a daemon's is a few kB (one count per
message and reason), so anything near this is not one."""

_NUMBER = (int, float)
_TOP: dict[str, tuple[type, ...]] = {
    "rollcan": (str,),
    "pid": (int,),
    "state": (str,),
    "time": _NUMBER,
    "started": _NUMBER,
    "uptime": _NUMBER,
    "health_interval": _NUMBER,
    "config": (str,),
    "rate_hz": _NUMBER,
    "bus": (dict,),
    "interval": _NUMBER,
    "rates": (dict,),
    "counts": (dict,),
    "stale": (list,),
}
"""The keys `format_status` and `is_current` read, and the JSON types they must have."""
_NESTED: dict[str, dict[str, tuple[type, ...]]] = {
    "bus": {"interface": (str,), "channel": (str, int), "up": (bool,)},
    "rates": {"rx": _NUMBER, "tx": _NUMBER, "steps": _NUMBER},
    "counts": {
        **{k: (int,) for k in ("received", "decoded", "ignored", "error_frames", "steps")},
        **{k: (int,) for k in ("overruns", "sent", "send_errors", "send_skipped")},
        **{k: (int,) for k in ("bus_errors", "bus_reopens")},
        **{k: (dict,) for k in ("rejected", "signal_rejected", "counter_jumps", "ignored_mux")},
        **{k: (dict,) for k in ("clipped", "not_finite_out", "went_stale")},
    },
    "last_step": {
        **{k: (*_NUMBER, type(None)) for k in ("phi", "p", "vy", "vx", "ltr")},
        **{k: (*_NUMBER, type(None)) for k in ("rollover_index", "time_to_rollover")},
        **{k: (str,) for k in ("phi_source", "vy_source", "warning_level")},
        "faults": (list,),
        "bus_fault": (bool,),
    },
}
_JSON_NAMES = {
    str: "a string",
    int: "a whole number",
    float: "a number",
    bool: "true or false",
    dict: "an object",
    list: "an array",
    type(None): "null",
}


def read_stats(path: str | Path) -> dict[str, Any]:
    """The stats file as written. FileNotFoundError; UnsafeFile (an OSError) if it is not
    a regular file under `STATS_MAX_BYTES`; ValueError, saying what is wrong, if it is not
    a rollcan stats file (a key missing, a value of another type)."""
    raw = read_regular(path, STATS_MAX_BYTES)
    try:
        data = json.loads(raw)
    except (ValueError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: not a rollcan stats file: not JSON: {exc}") from None
    problem = _malformed(data)
    if problem is not None:
        raise ValueError(f"{path}: not a rollcan stats file: {problem}")
    if data["version"] > STATS_VERSION:
        raise ValueError(f"{path}: stats version {data['version']}, this rollcan reads 1")
    return data  # type: ignore[no-any-return]


def _malformed(data: Any) -> str | None:
    """What keeps `data` from being a stats file `format_status` can show, or None."""
    if not isinstance(data, dict):
        return f"the JSON is {_JSON_NAMES.get(type(data), type(data).__name__)}, not an object"
    version = data.get("version")
    if not isinstance(version, int) or isinstance(version, bool) or version < 1:
        return f"version {version!r}: must be a whole number >= 1"
    if (problem := _check(data, _TOP, "")) is not None:
        return problem
    for key, spec in _NESTED.items():
        if key == "last_step" and data.get(key) is None:
            continue  # before the first step
        if not isinstance(data.get(key), dict):
            return _wrong(key, data.get(key), (dict,))
        if (problem := _check(data[key], spec, f"{key}.")) is not None:
            return problem
    if not all(isinstance(name, str) for name in data["stale"]):
        return "stale: must be an array of input names"
    if data["pid"] <= 0:
        return f"pid {data['pid']}: must be > 0"
    return None


def _check(table: dict[str, Any], spec: dict[str, tuple[type, ...]], prefix: str) -> str | None:
    for key, types in spec.items():
        if key not in table:
            return f"no {prefix}{key}"
        value = table[key]
        # bool is an int to Python, not to JSON; a NaN or infinite time is no time
        wrong_bool = isinstance(value, bool) and bool not in types
        if wrong_bool or not isinstance(value, types):
            return _wrong(prefix + key, value, types)
        if isinstance(value, float) and not math.isfinite(value):
            return f"{prefix}{key} = {value!r}: must be finite"
    return None


def _wrong(key: str, value: Any, types: tuple[type, ...]) -> str:
    want = " or ".join(_JSON_NAMES[t] for t in types if not (t is int and float in types))
    got = _JSON_NAMES.get(type(value), type(value).__name__)
    return f"{key} is {got} ({json.dumps(value)[:40]}), must be {want}"


FUTURE_SLACK = 1.0
"""s a file's time may be ahead of this clock (clock steps, rounding) before it is
called written in the future."""


def not_running(stats: dict[str, Any], now: float | None = None) -> str | None:
    """Why a file that says "running" does not show a running daemon, or None if it does:
    not written within three health intervals, written in the future (the clock was set
    back, or the file is not this host's), or its pid gone (killed without writing
    "stopped")."""
    now = time.time() if now is None else now
    age = now - stats["time"]
    if age < -FUTURE_SLACK:
        return (
            f"written {_duration(-age)} in the future: the clock was set back, or the file "
            "is not this host's daemon's"
        )
    if age > 3 * max(stats["health_interval"], 1.0) + 1.0:
        return f"not written for {_duration(age)}: is it still running?"
    if not pid_alive(stats["pid"]):
        return f"pid {stats['pid']} is not running: it ended without writing 'stopped'"
    return None


def pid_alive(pid: int) -> bool:
    """True unless no process `pid` exists (another user's process counts as alive). The
    pid is in the daemon's pid namespace: the same as status's on one host."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # PermissionError: it exists, it is another user's
        return True
    return True


def is_current(stats: dict[str, Any], now: float | None = None) -> bool:
    """True if the daemon runs: not stopped, and `not_running` finds nothing."""
    return bool(stats["state"] != "stopped" and not_running(stats, now) is None)


def _pairs(d: dict[str, Any]) -> str:
    flat = []
    for k, v in d.items():
        if isinstance(v, dict):
            flat += [(f"{k}:{k2}", v2) for k2, v2 in v.items()]
        else:
            flat.append((k, v))
    return ",".join(f"{k}={v}" for k, v in flat if v) or "none"


def _duration(seconds: float) -> str:
    s = int(seconds)
    if s < 120:
        return f"{seconds:.1f} s"
    h, m = divmod(s // 60, 60)
    return f"{h} h {m:02d} min" if h else f"{m} min {s % 60:02d} s"


def _num(x: float | None, fmt: str, scale: float = 1.0, unit: str = "") -> str:
    return "-" if x is None else f"{x * scale:{fmt}}{unit}"


def format_status(stats: dict[str, Any], now: float | None = None) -> str:
    """What `rollcan status` prints: state, bus, rates, counts, the last step's outputs."""
    now = time.time() if now is None else now
    c, bus, r = stats["counts"], stats["bus"], stats["rates"]
    age = now - stats["time"]
    state = stats["state"]
    if state != "stopped" and (why := not_running(stats, now)) is not None:
        state = f"{state}? ({why})"
    written = (
        f"written {_duration(max(age, 0.0))} ago"
        if age >= -FUTURE_SLACK
        else f"written {_duration(-age)} in the future"
    )
    every = stats.get("stats_interval")
    if isinstance(every, bool) or not isinstance(every, int | float):
        every = stats["health_interval"]  # a file of an older rollcan: its health lines'
    lines = [
        f"rollcan {stats['rollcan']}, pid {stats['pid']}: {state}, up {_duration(stats['uptime'])}"
        f" ({written}, every {every:g} s)",
        f"config    {stats['config']}, {stats['rate_hz']:g} Hz",
        f"bus       {bus['interface']} {bus['channel']}: {'up' if bus['up'] else 'DOWN'}, "
        f"{c['bus_errors']} errors, {c['bus_reopens']} reopens",
        f"rates     rx {r['rx']:.1f}/s  tx {r['tx']:.1f}/s  steps {r['steps']:.1f}/s "
        f"(over {stats['interval']:.1f} s)",
        f"frames    received {c['received']}  decoded {c['decoded']}  ignored {c['ignored']}  "
        f"error frames {c['error_frames']}  rejected {_pairs(c['rejected'])}",
        f"signals   rejected {_pairs(c['signal_rejected'])}",
        f"messages  counter jumps {_pairs(c['counter_jumps'])}  "
        f"other mux values {_pairs(c['ignored_mux'])}",
        f"loop      steps {c['steps']}  overruns {c['overruns']}",
        f"sent      {c['sent']}  send errors {c['send_errors']}  skipped {c['send_skipped']}  "
        f"clipped {_pairs(c['clipped'])}  not finite {_pairs(c['not_finite_out'])}",
        f"inputs    stale: {', '.join(stats['stale']) or 'none'}; "
        f"went stale: {_pairs(c['went_stale'])}",
    ]
    last = stats.get("last_step")
    if last is not None:
        lines += [
            f"estimate  roll {_num(last['phi'], '+.2f', _RAD, ' deg')} ({last['phi_source']}), "
            f"roll rate {_num(last['p'], '+.2f', _RAD, ' deg/s')}, "
            f"v_y {_num(last['vy'], '+.2f', unit=' m/s')} ({last['vy_source']}), "
            f"v_x {_num(last['vx'], '.1f', unit=' m/s')}",
            f"warning   {last['warning_level']}  LTR {_num(last['ltr'], '+.2f')}  "
            f"index {_num(last['rollover_index'], '+.2f')}  "
            f"time to rollover {_num(last['time_to_rollover'], '.2f', unit=' s')}  "
            f"faults {', '.join(last['faults']) or 'none'}"
            f"{'  FaultBus' if last['bus_fault'] else ''}",
        ]
    return "\n".join(lines)
