"""What the estimators learnt of the car, kept across restarts in a state file.

The daemon loads the file at start, writes it every `SAVE_INTERVAL` s and when it stops;
`rollcan replay --state FILE` loads and saves the same file, so a recorded drive can warm it
up. By default it is `$STATE_DIRECTORY/adapted.toml` (systemd sets STATE_DIRECTORY for a
unit with `StateDirectory=rollcan`); the config's `state_file` key names another path, or
`false` for none.

The file is TOML, written by `rollcan.files.write_atomic` (a new temporary file in the
same folder, then rename; never through a symlink) and read back only if it is a regular
file under `STATE_MAX_BYTES`. It names the vehicle file it was learnt on by a hash of its
parameters: a state learnt on another vehicle file, a file that cannot be read, or one
the estimators refuse (`EstimatorBank.restore_adaptation`: implausible biases) is ignored
with a warning, the estimators start from the vehicle file, and the file is renamed aside
rather than overwritten (`StateFile`).
"""

from __future__ import annotations

import errno
import hashlib
import logging
import math
import os
import time
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

from rollcan.files import UnsafeFile, read_regular, write_atomic
from rollcan.vehicle import ConfigError, VehicleParams, toml_value, vehicle_to_toml

log = logging.getLogger(__name__)

STATE_NAME = "adapted.toml"
STATE_VERSION = 1
SAVE_INTERVAL = 300.0
"""s between the daemon's writes of the state file."""


def default_state_path() -> Path | None:
    """`$STATE_DIRECTORY/adapted.toml` when systemd sets STATE_DIRECTORY, else None."""
    state_dir = os.environ.get("STATE_DIRECTORY", "").split(":")[0]
    return Path(state_dir) / STATE_NAME if state_dir else None


def state_path_from_config(data: dict[str, Any], base_dir: Path, source: str) -> Path | None:
    """The `state_file` key: a path (relative to the config's folder), false for none;
    absent: `default_state_path()`."""
    value = data.get("state_file")
    if value is None:
        return default_state_path()
    if value is False:
        return None
    if isinstance(value, str) and value:
        path = Path(value).expanduser()
        return path if path.is_absolute() else base_dir / path
    raise ConfigError(f"{source}: state_file = {value!r}: must be a file path or false")


def vehicle_key(vehicle: VehicleParams) -> str:
    """A short hash of every parameter of a vehicle file."""
    return hashlib.sha256(vehicle_to_toml(vehicle).encode()).hexdigest()[:16]


def state_to_toml(state: dict[str, Any], vehicle: VehicleParams) -> str:
    """The bank's `adaptation_state()` as the state file's text."""
    lines = [
        "# What rollcan learnt of this vehicle while driving; rewritten by rollcan.",
        f"version = {STATE_VERSION}",
        f"vehicle = {toml_value(vehicle.name)}",
        f'vehicle_key = "{vehicle_key(vehicle)}"',
        f'saved = "{time.strftime("%Y-%m-%dT%H:%M:%S%z")}"',
        "",
        "[biases]",
    ]
    for key in ("gyro_bias", "gyro_bias_var", "accel_bias", "accel_bias_var"):
        lines.append(f"{key} = {_float(state[key])}")
    roll = state.get("roll")
    if isinstance(roll, dict):
        lines += ["", "[roll]", f"dt = {_float(roll['dt'])}"]
        lines.append("sums = [" + ", ".join(_float(v) for v in roll["sums"]) + "]")
    if state.get("unloaded_gain") is not None:
        lines += ["", "[load]", f"unloaded_gain = {_float(state['unloaded_gain'])}"]
        if state.get("unloaded_assumed"):
            lines.append("unloaded_assumed = true  # the data sheet's, the car first learnt loaded")
    return "\n".join(lines) + "\n"


def _float(x: float) -> str:
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return repr(float(x))


STATE_MAX_BYTES = 1 << 20
"""The largest state file read: rollcan's are under 1 kB."""


class StateRefused(ValueError):
    """A state file that is there but cannot be used; the message says why."""


def read_state(path: Path, vehicle: VehicleParams) -> dict[str, Any] | None:
    """The state learnt on `vehicle` from `path`: None if there is no file; StateRefused
    if it is not a regular file under `STATE_MAX_BYTES`, cannot be read, or is not a
    state file of this vehicle file."""
    try:
        text = read_regular(path, STATE_MAX_BYTES).decode("utf-8")
    except FileNotFoundError:
        return None
    except UnsafeFile as exc:
        raise StateRefused(str(exc).removeprefix(f"{path}: ")) from None
    except (OSError, UnicodeDecodeError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        raise StateRefused(f"cannot read it: {reason}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise StateRefused(f"not valid TOML: {exc}") from None
    if data.get("version") != STATE_VERSION:
        raise StateRefused(f"version {data.get('version')!r}, this rollcan reads {STATE_VERSION}")
    key = vehicle_key(vehicle)
    if data.get("vehicle_key") != key:
        # The name alone does not tell two vehicle files apart (a recalibrated car keeps
        # its name): the hash of the parameters does.
        raise StateRefused(
            f"it was learnt on another vehicle file ({data.get('vehicle')!r}, parameters "
            f"hash {data.get('vehicle_key')!r}), not on this one ({vehicle.name!r}, hash "
            f"{key!r}): its parameters differ"
        )
    biases = data.get("biases")
    if not isinstance(biases, dict):
        raise StateRefused("no [biases] table")
    state: dict[str, Any] = dict(biases)
    if isinstance(data.get("roll"), dict):
        state["roll"] = dict(data["roll"])
    load = data.get("load")
    if isinstance(load, dict):
        for key in ("unloaded_gain", "unloaded_assumed"):
            if key in load:
                state[key] = load[key]
    return state


def load_state(path: Path, vehicle: VehicleParams) -> dict[str, Any] | None:
    """`read_state`, or None (logged in one line) when there is none or it is refused."""
    try:
        state = read_state(path, vehicle)
    except StateRefused as exc:
        log.warning("adapted state %s ignored: %s", path, exc)
        return None
    if state is None:
        log.info("no adapted state in %s yet: starting from the vehicle file", path)
    return state


def save_state(path: Path, state: dict[str, Any], vehicle: VehicleParams) -> bool:
    """Write the state file atomically; False (logged) if it cannot be written."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        # 0600: only rollcan reads it (the unit's StateDirectory is its own anyway).
        write_atomic(path, state_to_toml(state, vehicle), 0o600)
    except OSError as exc:
        log.warning("adapted state not saved to %s: %s", path, exc)
        return False
    return True


class StateFile:
    """The state file of one run: loaded at start, saved while running and at stop.

    A file that is there but refused (unreadable, not a regular file, too large, another
    vehicle file's, implausible) is not overwritten: at start it is renamed aside to
    `<name>.refused-<time>`, kept for whoever wants it, and what this run learns is saved
    under the usual name, so the next start finds a usable file. If it cannot be renamed,
    this run saves nothing (said once).
    """

    def __init__(self, path: Path, vehicle: VehicleParams) -> None:
        self.path = path
        self.vehicle = vehicle
        self.loaded = False
        self.may_save = True
        self.kept_as: Path | None = None
        """Where the refused file went."""

    def load_into(self, restore: Callable[[dict[str, Any]], None]) -> bool:
        """Give the file's state to `restore` (which raises ValueError or TypeError to
        refuse it); True if it was taken."""
        try:
            state = read_state(self.path, self.vehicle)
            if state is None:
                log.info("no adapted state in %s yet: starting from the vehicle file", self.path)
                return False
            restore(state)
        except (ValueError, TypeError) as exc:
            self._refuse(str(exc))
            return False
        self.loaded = True
        return True

    def _refuse(self, reason: str) -> None:
        try:
            self.kept_as = _set_aside(self.path)
        except OSError as exc:
            self.may_save = False
            log.warning(
                "adapted state %s ignored: %s; it cannot be renamed aside (%s), so this run "
                "does not save over it: starting from the vehicle file",
                self.path,
                reason,
                exc.strerror or exc,
            )
            return
        log.warning(
            "adapted state %s ignored: %s; kept as %s, what is learnt now is saved to %s: "
            "starting from the vehicle file",
            self.path,
            reason,
            self.kept_as.name,
            self.path.name,
        )

    def save(self, state: dict[str, Any]) -> bool:
        """`save_state` unless a refused file could not be renamed aside."""
        if not self.may_save:
            return False
        return save_state(self.path, state, self.vehicle)


def _set_aside(path: Path) -> Path:
    """Rename `path` (a file, FIFO or symlink: the entry itself) to a free
    `<name>.refused-<time>[-n]` in its folder."""
    if path.is_dir() and not path.is_symlink():  # a config mistake: not rollcan's to move
        raise IsADirectoryError(errno.EISDIR, "it is a directory", str(path))
    stamp = time.strftime("%Y%m%dT%H%M%S")
    for n in range(100):
        aside = path.with_name(f"{path.name}.refused-{stamp}{f'-{n}' if n else ''}")
        # In rollcan's own state folder: nothing else makes these names between the check
        # and the rename (Python has no rename that refuses to replace).
        if not os.path.lexists(aside):
            os.rename(path, aside)
            return aside
    raise FileExistsError(f"{path.name}.refused-{stamp}-*: 100 of them already")
