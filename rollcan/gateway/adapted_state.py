"""What the estimators learnt of the car, kept across restarts in a state file.

The daemon loads the file at start, writes it every `SAVE_INTERVAL` s and when it stops;
`rollcan replay --state FILE` loads and saves the same file, so a recorded drive can warm it
up. By default it is `$STATE_DIRECTORY/adapted.toml` (systemd sets STATE_DIRECTORY for a
unit with `StateDirectory=rollcan`); the config's `state_file` key names another path, or
`false` for none.

The file is TOML, written atomically (a temporary file in the same folder, then rename).
It names the vehicle file it was learnt on by a hash of its parameters: a state learnt
on another vehicle, or a file that cannot be read, is ignored with a warning and the
estimators start from the vehicle file.
"""

from __future__ import annotations

import hashlib
import logging
import math
import os
import tempfile
import time
import tomllib
from pathlib import Path
from typing import Any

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
    return "\n".join(lines) + "\n"


def _float(x: float) -> str:
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return repr(float(x))


def load_state(path: Path, vehicle: VehicleParams) -> dict[str, Any] | None:
    """The state learnt on `vehicle` from `path`, or None (logged) when there is none,
    it belongs to another vehicle file, or it cannot be read."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        log.info("no adapted state in %s yet: starting from the vehicle file", path)
        return None
    except (OSError, UnicodeDecodeError) as exc:
        log.warning("adapted state %s ignored: cannot read it: %s", path, exc)
        return None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        log.warning("adapted state %s ignored: not valid TOML: %s", path, exc)
        return None
    if data.get("version") != STATE_VERSION:
        log.warning("adapted state %s ignored: version %r", path, data.get("version"))
        return None
    if data.get("vehicle_key") != vehicle_key(vehicle):
        log.warning(
            "adapted state %s ignored: it was learnt on another vehicle file (%r), not on %r",
            path,
            data.get("vehicle"),
            vehicle.name,
        )
        return None
    biases = data.get("biases")
    if not isinstance(biases, dict):
        log.warning("adapted state %s ignored: no [biases] table", path)
        return None
    state: dict[str, Any] = dict(biases)
    if isinstance(data.get("roll"), dict):
        state["roll"] = dict(data["roll"])
    return state


def save_state(path: Path, state: dict[str, Any], vehicle: VehicleParams) -> bool:
    """Write the state file atomically; False (logged) if it cannot be written."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as f:
                f.write(state_to_toml(state, vehicle))
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
    except OSError as exc:
        log.warning("adapted state not saved to %s: %s", path, exc)
        return False
    return True
