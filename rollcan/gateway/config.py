"""The gateway configuration: TOML in, frozen dataclasses out, validated against the DBC.

Every error is a `ConfigError` naming the file, the key and the allowed range. With no
file at all, `default_config()` runs on python-can's `virtual` interface with the
project DBC, the default vehicle and the built-in mapping for the project DBC.

A config file (all keys optional; see docs/gateway.md for a complete example)::

    dbc = "my_car.dbc"            # relative to the config file; default: the project DBC
    rate_hz = 100.0               # loop rate, Hz
    health_interval = 60.0        # s between health lines on stderr (and stats writes)
    stats_file = "stats.json"     # default $RUNTIME_DIRECTORY/stats.json; false: none
    prometheus_file = "rollcan.prom"  # node_exporter textfile collector; default none
    vehicle = "vehicle.toml"      # or an inline [vehicle] table
    [bus]        interface, channel, bitrate, exit_on_error, reopen_min, reopen_max, [bus.kwargs]
    [estimator]  rollcan.estimation.EstimatorConfig fields (estimator_config_from_dict)
    [output]     dbc, state_message, warning_message
    [inputs.<name>]  one table per estimator input (see `InputMapping`); a file that has an
                     [inputs] table maps exactly the inputs it lists.
    [messages.<name>]  period, timeout, counter_signal, crc_signal, crc_algorithm, data_id
                     shared by every input read from that message (an input may override).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import can.interfaces
import cantools
from cantools.database.can import Database, Message

from rollcan.estimation import EstimatorConfig, estimator_config_from_dict
from rollcan.estimation.signals import INPUT_OF_FIELD, Input
from rollcan.gateway.e2e import CRC_ALGORITHMS
from rollcan.gateway.stats import paths_from_config
from rollcan.resources import project_dbc_path
from rollcan.vehicle import (
    ConfigError,
    G,
    VehicleParams,
    load_vehicle,
    read_toml,
    vehicle_from_dict,
)

INPUT_FLAGS: dict[str, Input] = INPUT_OF_FIELD
"""Estimator input name (an `Inputs` field) -> its validity bit."""

UNITS: dict[str, float] = {
    "": 1.0,
    "rad": 1.0,
    "rad/s": 1.0,
    "m/s": 1.0,
    "m/s^2": 1.0,
    "deg": math.pi / 180.0,
    "deg/s": math.pi / 180.0,
    "km/h": 1.0 / 3.6,
    "mph": 0.44704,
    "g": G,
}
"""Unit names a mapping may convert from, with the factor to SI."""

DEFAULT_TIMEOUT_PERIODS = 5.0
"""A signal is stale after this many expected periods without a good frame (default)."""

STATE_MESSAGE = "ROLLCAN_STATE"
WARNING_MESSAGE = "ROLLCAN_WARNING"


@dataclass(frozen=True, slots=True)
class BusConfig:
    """Which python-can bus to open, and what to do when it fails.

    reopen_min / reopen_max: exponential back-off bounds between reopen attempts, s.
    exit_on_error: exit with status 1 on a bus error instead of reopening.
    """

    interface: str = "virtual"
    channel: str | int = "rollcan"  # some interfaces (kvaser, ixxat) number their channels
    bitrate: int | None = None
    kwargs: dict[str, Any] = field(default_factory=dict)
    reopen_min: float = 0.1
    reopen_max: float = 10.0
    exit_on_error: bool = False


@dataclass(frozen=True, slots=True)
class InputMapping:
    """Where one estimator input comes from, and how to convert it to SI.

    SI value = DBC physical value * scale + offset (scale already holds `unit` and, for
    `per_steering_ratio`, 1 / steering ratio). period, timeout: s. The checks (valid
    signal: nonzero = valid; alive counter; CRC byte with a named algorithm and data ID)
    are per message: inputs that share a message must agree on them.
    """

    name: str
    message: str
    signal: str
    scale: float = 1.0
    offset: float = 0.0
    period: float = 0.01
    timeout: float = 0.05
    valid_signal: str | None = None
    counter_signal: str | None = None
    crc_signal: str | None = None
    crc_algorithm: str | None = None
    data_id: int | None = None

    @property
    def flag(self) -> Input:
        """This input's bit in `Inputs.valid`."""
        return INPUT_FLAGS[self.name]


@dataclass(frozen=True, slots=True)
class OutputConfig:
    """The DBC and message names rollcan encodes its own frames with."""

    dbc: Path = field(default_factory=project_dbc_path)
    state_message: str = STATE_MESSAGE
    warning_message: str = WARNING_MESSAGE


@dataclass(frozen=True, slots=True)
class GatewayConfig:
    """Everything `rollcan run` needs, resolved and validated. rate_hz in Hz, intervals in s."""

    source: str = "<defaults>"
    dbc: Path = field(default_factory=project_dbc_path)
    bus: BusConfig = field(default_factory=BusConfig)
    rate_hz: float = 100.0
    health_interval: float = 60.0
    vehicle: VehicleParams = field(default_factory=VehicleParams)
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    output: OutputConfig = field(default_factory=OutputConfig)
    inputs: tuple[InputMapping, ...] = ()
    stats_file: Path | None = None
    """The daemon's JSON stats (rollcan.gateway.stats); None: not written."""
    prometheus_file: Path | None = None

    @property
    def period(self) -> float:
        """Loop period, s."""
        return 1.0 / self.rate_hz


_TOP_KEYS = {
    "dbc",
    "rate_hz",
    "health_interval",
    "vehicle",
    "bus",
    "estimator",
    "output",
    "inputs",
    "messages",
    "stats_file",
    "prometheus_file",
}
_MESSAGE_KEYS = {
    "period",
    "timeout",
    "counter_signal",
    "crc_signal",
    "crc_algorithm",
    "data_id",
}
_BUS_KEYS = {
    "interface",
    "channel",
    "bitrate",
    "kwargs",
    "reopen_min",
    "reopen_max",
    "exit_on_error",
}
_OUTPUT_KEYS = {"dbc", "state_message", "warning_message"}
_INPUT_KEYS = {
    "message",
    "signal",
    "scale",
    "offset",
    "unit",
    "per_steering_ratio",
    "period",
    "timeout",
    "valid_signal",
    "counter_signal",
    "crc_signal",
    "crc_algorithm",
    "data_id",
}


def load_database(path: Path, source: str = "dbc") -> Database:
    """Parse a DBC (or any format cantools reads), as a ConfigError if it cannot."""
    try:
        db = cantools.database.load_file(str(path), strict=True)
    except FileNotFoundError:
        raise ConfigError(f"{source}: {path}: no such file") from None
    except Exception as exc:  # cantools raises several parser types; all mean "bad file"
        raise ConfigError(f"{source}: {path}: cannot parse: {exc}") from None
    if not isinstance(db, Database):
        raise ConfigError(f"{source}: {path}: not a CAN database")
    return db


def default_config() -> GatewayConfig:
    """The no-config setup: virtual bus, project DBC, default vehicle, default mapping."""
    return config_from_dict({}, "<defaults>", base_dir=Path.cwd())


def load_config(path: str | Path | None) -> GatewayConfig:
    """Load and validate a config file; None gives `default_config()`."""
    if path is None:
        return default_config()
    path = Path(path)
    return config_from_dict(read_toml(path), str(path), base_dir=path.parent)


def config_from_dict(data: dict[str, Any], source: str, base_dir: Path) -> GatewayConfig:
    """Build and validate a config from a parsed TOML document (paths relative to base_dir)."""
    _check_keys(data, _TOP_KEYS, source, "")
    dbc = _path(data.get("dbc"), base_dir, source, "dbc") or project_dbc_path()
    db = load_database(dbc, f"{source}: dbc")
    rate_hz = _number(data, "rate_hz", 100.0, source, "", lo=1.0, hi=1000.0)
    health = _number(data, "health_interval", 60.0, source, "", lo=0.1, hi=86400.0)
    vehicle = _vehicle(data.get("vehicle"), base_dir, source)
    table = data.get("estimator", {})
    if not isinstance(table, dict):
        raise ConfigError(f"{source}: estimator: must be a table")
    estimator = estimator_config_from_dict(table, f"{source}: [estimator]")
    if 1.0 / rate_hz > estimator.max_dt:
        raise ConfigError(
            f"{source}: estimator.max_dt = {estimator.max_dt!r}: must be at least the loop "
            f"period 1 / rate_hz = {1.0 / rate_hz:g} s, or every step restarts the estimators"
        )
    bus = _bus(data.get("bus", {}), source)
    output = _output(data.get("output", {}), base_dir, source)
    if "inputs" in data:
        tables = data["inputs"]
        if not isinstance(tables, dict):
            raise ConfigError(f"{source}: inputs: must be a table of tables")
        if not tables:
            raise ConfigError(
                f"{source}: inputs: maps no input; map at least one of {', '.join(INPUT_FLAGS)}"
            )
    elif dbc.resolve() == project_dbc_path().resolve():
        tables = project_mapping_tables()
    else:
        raise ConfigError(f"{source}: inputs: required when dbc is not the project DBC")
    shared = data.get("messages", {})
    if not isinstance(shared, dict) or not all(isinstance(t, dict) for t in shared.values()):
        raise ConfigError(f"{source}: messages: must be a table of tables")
    for name, table in shared.items():
        _message(db, name, source, f"messages.{name}")
        _check_keys(table, _MESSAGE_KEYS, source, f"messages.{name}")
    inputs = tuple(
        _input(name, {**shared.get(table.get("message"), {}), **table}, db, vehicle, source)
        if isinstance(table, dict) and isinstance(table.get("message"), str)
        else _input(name, table, db, vehicle, source)
        for name, table in sorted(tables.items())
    )
    _check_shared_checks(inputs, source)
    _check_one_input_per_signal(inputs, source)
    stats_file, prometheus_file = paths_from_config(data, base_dir, source)
    return GatewayConfig(
        source=source,
        dbc=dbc,
        bus=bus,
        rate_hz=rate_hz,
        health_interval=health,
        vehicle=vehicle,
        estimator=estimator,
        output=output,
        inputs=inputs,
        stats_file=stats_file,
        prometheus_file=prometheus_file,
    )


def project_mapping_tables() -> dict[str, dict[str, Any]]:
    """The built-in [inputs] tables for the project DBC (dbc/rollcan.dbc)."""

    def e2e(message: str) -> dict[str, Any]:
        return {
            "message": message,
            "counter_signal": f"{message}_COUNTER",
            "crc_signal": f"{message}_CRC",
            "crc_algorithm": "crc8_sae_j1850",
        }

    def wheel(corner: str) -> dict[str, Any]:
        return {**e2e("WHEEL_SPEEDS"), "signal": f"WheelSpeed{corner}", "unit": "km/h"}

    return {
        "delta_f": {
            **e2e("STEERING"),
            "signal": "SteeringWheelAngle",
            "unit": "deg",
            "per_steering_ratio": True,
            "valid_signal": "SteeringAngleValid",
        },
        "wheel_fl": wheel("FL"),
        "wheel_fr": wheel("FR"),
        "wheel_rl": wheel("RL"),
        "wheel_rr": wheel("RR"),
        "yaw_rate": {
            **e2e("IMU_YAW_ACCEL"),
            "signal": "YawRate",
            "unit": "deg/s",
            "valid_signal": "YawRateValid",
        },
        "ay_m": {**e2e("IMU_YAW_ACCEL"), "signal": "LatAccel", "valid_signal": "LatAccelValid"},
        "ax_m": {
            **e2e("IMU_YAW_ACCEL"),
            "signal": "LongAccel",
            "valid_signal": "LongAccelValid",
        },
        "roll_rate": {
            **e2e("IMU_ROLL"),
            "signal": "RollRate",
            "unit": "deg/s",
            "valid_signal": "RollRateValid",
        },
    }


def with_bus(config: GatewayConfig, **overrides: Any) -> GatewayConfig:
    """A copy with some [bus] values replaced (command-line overrides); None keeps a value."""
    changes = {k: v for k, v in overrides.items() if v is not None}
    if "interface" in changes:
        check_interface(changes["interface"], "--interface")
    return replace(config, bus=replace(config.bus, **changes))


def check_interface(name: str, where: str) -> None:
    """ConfigError unless python-can knows interface `name` (plugins included).

    An unknown name would fail at every reopen, for ever; it is a config error instead.
    """
    if name not in can.interfaces.VALID_INTERFACES:
        raise ConfigError(
            f"{where} = {name!r}: no such python-can interface; known: "
            f"{', '.join(sorted(can.interfaces.VALID_INTERFACES))}"
        )


def describe(config: GatewayConfig) -> str:
    """A human-readable summary of the resolved config, as `rollcan check-config` prints."""
    bus = config.bus
    lines = [
        f"config   {config.source}",
        f"dbc      {config.dbc}",
        f"bus      interface={bus.interface} channel={bus.channel} bitrate={bus.bitrate} "
        f"kwargs={bus.kwargs} exit_on_error={bus.exit_on_error}",
        f"loop     {config.rate_hz:g} Hz, health line every {config.health_interval:g} s",
        f"stats    {config.stats_file or 'none'}, prometheus {config.prometheus_file or 'none'}",
        f"vehicle  {config.vehicle.name} (steering ratio {config.vehicle.steering_ratio:g})",
        f"output   {config.output.state_message}, {config.output.warning_message} "
        f"from {config.output.dbc}",
        "inputs   SI = value * scale + offset",
    ]
    mapped = {m.name: m for m in config.inputs}
    for name in INPUT_FLAGS:
        m = mapped.get(name)
        if m is None:
            lines.append(f"  {name:<9} (not mapped: never valid)")
            continue
        checks = [
            f"valid={m.valid_signal}" if m.valid_signal else "",
            f"counter={m.counter_signal}" if m.counter_signal else "",
            f"crc={m.crc_signal}:{m.crc_algorithm}:data_id={m.data_id}" if m.crc_signal else "",
        ]
        line = (
            f"  {name:<9} {m.message}.{m.signal} scale={m.scale:.9g} offset={m.offset:g} "
            f"period={m.period * 1e3:g} ms timeout={m.timeout * 1e3:g} ms"
        )
        lines.append(" ".join([line, *(c for c in checks if c)]))
    return "\n".join(lines)


# --- helpers ----------------------------------------------------------------------------


def _check_keys(table: dict[str, Any], known: set[str], source: str, prefix: str) -> None:
    unknown = sorted(set(table) - known)
    if unknown:
        where = f"{prefix}." if prefix else ""
        raise ConfigError(
            f"{source}: unknown key(s) {', '.join(where + k for k in unknown)}; "
            f"known: {', '.join(sorted(known))}"
        )


def _number(
    table: dict[str, Any],
    key: str,
    default: float,
    source: str,
    prefix: str,
    lo: float,
    hi: float,
) -> float:
    value = table.get(key, default)
    name = f"{prefix}.{key}" if prefix else key
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"{source}: {name} = {value!r}: must be a number in [{lo:g}, {hi:g}]")
    if not (math.isfinite(value) and lo <= value <= hi):
        raise ConfigError(f"{source}: {name} = {value!r}: must be in [{lo:g}, {hi:g}]")
    return float(value)


def _string(table: dict[str, Any], key: str, source: str, prefix: str) -> str | None:
    value = table.get(key)
    if value is not None and not (isinstance(value, str) and value):
        raise ConfigError(f"{source}: {prefix}.{key} = {value!r}: must be a non-empty string")
    return value


def _path(value: Any, base_dir: Path, source: str, key: str) -> Path | None:
    if value is None:
        return None
    if not isinstance(value, str) or not value:
        raise ConfigError(f"{source}: {key} = {value!r}: must be a file path")
    path = Path(value).expanduser()
    return path if path.is_absolute() else base_dir / path


def _vehicle(value: Any, base_dir: Path, source: str) -> VehicleParams:
    if value is None:
        return VehicleParams()
    if isinstance(value, dict):
        return vehicle_from_dict(value, f"{source}: [vehicle]")
    path = _path(value, base_dir, source, "vehicle")
    assert path is not None
    if not path.is_file():
        raise ConfigError(f"{source}: vehicle = {value!r}: no such file {path}")
    return load_vehicle(path)


def _bus(table: Any, source: str) -> BusConfig:
    if not isinstance(table, dict):
        raise ConfigError(f"{source}: bus: must be a table")
    _check_keys(table, _BUS_KEYS, source, "bus")
    interface = _string(table, "interface", source, "bus") or "virtual"
    check_interface(interface, f"{source}: bus.interface")
    channel = table.get("channel", "rollcan")
    if not isinstance(channel, str | int) or isinstance(channel, bool):
        raise ConfigError(f"{source}: bus.channel = {channel!r}: must be a string or integer")
    bitrate = table.get("bitrate")
    if bitrate is not None and (
        isinstance(bitrate, bool) or not isinstance(bitrate, int) or not 1 <= bitrate <= 8_000_000
    ):
        raise ConfigError(f"{source}: bus.bitrate = {bitrate!r}: must be an integer in [1, 8e6]")
    kwargs = table.get("kwargs", {})
    if not isinstance(kwargs, dict):
        raise ConfigError(f"{source}: bus.kwargs: must be a table")
    lo = _number(table, "reopen_min", 0.1, source, "bus", lo=0.001, hi=60.0)
    hi = _number(table, "reopen_max", 10.0, source, "bus", lo=lo, hi=3600.0)
    exit_on_error = table.get("exit_on_error", False)
    if not isinstance(exit_on_error, bool):
        raise ConfigError(f"{source}: bus.exit_on_error = {exit_on_error!r}: must be true/false")
    return BusConfig(interface, channel, bitrate, dict(kwargs), lo, hi, exit_on_error)


def _output(table: Any, base_dir: Path, source: str) -> OutputConfig:
    if not isinstance(table, dict):
        raise ConfigError(f"{source}: output: must be a table")
    _check_keys(table, _OUTPUT_KEYS, source, "output")
    dbc = _path(table.get("dbc"), base_dir, source, "output.dbc") or project_dbc_path()
    db = load_database(dbc, f"{source}: output.dbc")
    state = _string(table, "state_message", source, "output") or STATE_MESSAGE
    warning = _string(table, "warning_message", source, "output") or WARNING_MESSAGE
    reference = load_database(project_dbc_path(), "project dbc")
    for key, name, ref in (
        ("state_message", state, STATE_MESSAGE),
        ("warning_message", warning, WARNING_MESSAGE),
    ):
        message = _message(db, name, source, f"output.{key}")
        needed = {s.name for s in reference.get_message_by_name(ref).signals}
        # The encoder fills the project's signal names; the CRC and counter follow the name.
        needed = {n.replace(ref, name) for n in needed}
        missing = sorted(needed - {s.name for s in message.signals})
        if missing:
            raise ConfigError(f"{source}: output.{key} = {name!r}: lacks signals {missing}")
    return OutputConfig(dbc, state, warning)


def _message(db: Database, name: Any, source: str, key: str) -> Message:
    if not isinstance(name, str):
        raise ConfigError(f"{source}: {key} = {name!r}: must be a message name (a string)")
    try:
        return db.get_message_by_name(name)
    except KeyError:
        known = ", ".join(sorted(m.name for m in db.messages))
        raise ConfigError(f"{source}: {key} = {name!r}: no such message; known: {known}") from None


def _signal_name(message: Message, table: dict[str, Any], key: str, source: str, prefix: str):
    name = _string(table, key, source, prefix)
    if name is None:
        return None
    if name not in {s.name for s in message.signals}:
        known = ", ".join(s.name for s in message.signals)
        raise ConfigError(
            f"{source}: {prefix}.{key} = {name!r}: no such signal in {message.name}; known: {known}"
        )
    return name


def _input(
    name: str, table: Any, db: Database, vehicle: VehicleParams, source: str
) -> InputMapping:
    prefix = f"inputs.{name}"
    if name not in INPUT_FLAGS:
        raise ConfigError(f"{source}: {prefix}: unknown input; known: {', '.join(INPUT_FLAGS)}")
    if not isinstance(table, dict):
        raise ConfigError(f"{source}: {prefix}: must be a table")
    _check_keys(table, _INPUT_KEYS, source, prefix)
    for key in ("message", "signal"):
        if key not in table:
            raise ConfigError(f"{source}: {prefix}.{key}: required")
    message = _message(db, table["message"], source, f"{prefix}.message")
    signal = _signal_name(message, table, "signal", source, prefix)
    unit = table.get("unit", "")
    if not isinstance(unit, str) or unit not in UNITS:
        raise ConfigError(
            f"{source}: {prefix}.unit = {unit!r}: must be one of {', '.join(map(repr, UNITS))}"
        )
    scale = _number(table, "scale", 1.0, source, prefix, lo=-1e9, hi=1e9)
    if scale == 0.0:
        raise ConfigError(f"{source}: {prefix}.scale = 0: must be nonzero")
    scale *= UNITS[unit]
    per_ratio = table.get("per_steering_ratio", False)
    if not isinstance(per_ratio, bool):
        raise ConfigError(f"{source}: {prefix}.per_steering_ratio = {per_ratio!r}: true/false")
    if per_ratio:
        scale /= vehicle.steering_ratio
    offset = _number(table, "offset", 0.0, source, prefix, lo=-1e9, hi=1e9)
    cycle = message.cycle_time / 1000.0 if message.cycle_time else None
    if "period" not in table and cycle is None:
        raise ConfigError(
            f"{source}: {prefix}.period: required, {message.name} has no GenMsgCycleTime"
        )
    period = _number(table, "period", cycle or 0.01, source, prefix, lo=0.0001, hi=60.0)
    timeout = _number(
        table, "timeout", DEFAULT_TIMEOUT_PERIODS * period, source, prefix, lo=period, hi=600.0
    )
    counter = _signal_name(message, table, "counter_signal", source, prefix)
    if counter is not None:
        sig = message.get_signal_by_name(counter)
        if sig.is_signed or sig.scale != 1 or sig.offset != 0 or not 1 <= sig.length <= 16:
            raise ConfigError(
                f"{source}: {prefix}.counter_signal = {counter!r}: must be an unsigned raw "
                "integer of 1..16 bits"
            )
    crc = _signal_name(message, table, "crc_signal", source, prefix)
    algorithm = table.get("crc_algorithm")
    data_id = table.get("data_id")
    if crc is not None:
        crc_byte_index(message, crc, source, prefix)
        if algorithm is None:
            algorithm = "crc8_sae_j1850"
        if not isinstance(algorithm, str) or algorithm not in CRC_ALGORITHMS:
            raise ConfigError(
                f"{source}: {prefix}.crc_algorithm = {algorithm!r}: must be one of "
                f"{', '.join(sorted(CRC_ALGORITHMS))}"
            )
        if data_id is None:
            data_id = message.frame_id & 0xFF  # the project's convention (see e2e.py)
        if isinstance(data_id, bool) or not isinstance(data_id, int) or not 0 <= data_id <= 255:
            raise ConfigError(f"{source}: {prefix}.data_id = {data_id!r}: must be in [0, 255]")
    elif algorithm is not None or data_id is not None:
        raise ConfigError(f"{source}: {prefix}: crc_algorithm/data_id need crc_signal")
    return InputMapping(
        name=name,
        message=message.name,
        signal=signal,
        scale=scale,
        offset=offset,
        period=period,
        timeout=timeout,
        valid_signal=_signal_name(message, table, "valid_signal", source, prefix),
        counter_signal=counter,
        crc_signal=crc,
        crc_algorithm=algorithm,
        data_id=data_id,
    )


def crc_byte_index(message: Message, crc_signal: str, source: str = "", prefix: str = "") -> int:
    """The payload byte that holds `crc_signal`; it must be one whole byte."""
    sig = message.get_signal_by_name(crc_signal)
    aligned = sig.start % 8 == (0 if sig.byte_order == "little_endian" else 7)
    if sig.length != 8 or not aligned or sig.is_signed:
        raise ConfigError(
            f"{source}: {prefix}.crc_signal = {crc_signal!r}: must be one whole unsigned byte"
        )
    return sig.start // 8


def _check_shared_checks(inputs: tuple[InputMapping, ...], source: str) -> None:
    """Inputs in one message share its checks: a mismatch is a config error, not a guess."""
    first: dict[str, InputMapping] = {}
    for m in inputs:
        other = first.setdefault(m.message, m)
        mine = (m.counter_signal, m.crc_signal, m.crc_algorithm, m.data_id)
        theirs = (other.counter_signal, other.crc_signal, other.crc_algorithm, other.data_id)
        if mine != theirs:
            raise ConfigError(
                f"{source}: inputs.{m.name} and inputs.{other.name} read message {m.message} "
                f"with different counter/CRC settings {mine} vs {theirs}"
            )


def _check_one_input_per_signal(inputs: tuple[InputMapping, ...], source: str) -> None:
    """One DBC signal is one sensor: read by two inputs, one of them is surely wrong."""
    seen: dict[tuple[str, str], str] = {}
    for m in inputs:
        other = seen.setdefault((m.message, m.signal), m.name)
        if other != m.name:
            raise ConfigError(
                f"{source}: inputs.{m.name}.signal = {m.signal!r}: {m.message}.{m.signal} is "
                f"already read by inputs.{other}; each signal can feed one input only"
            )
