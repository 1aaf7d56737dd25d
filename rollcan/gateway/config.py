"""The gateway configuration's loader: TOML in, `rollcan.gateway.schema` dataclasses out.

Every error is a `ConfigError` naming the file, the key and the allowed range. With no
file at all, `default_config()` runs on python-can's `udp_multicast` interface (frames
between the processes of this host) with the project DBC, the default vehicle and the
built-in mapping for the project DBC (rollcan/data/mappings/rollcan.toml, a config file
like any car's).

A config file (all keys optional; see docs/gateway.md for a complete example)::

    dbc = "my_car.dbc"            # relative to the config file; default: the project DBC
    rate_hz = 100.0               # loop rate, Hz
    health_interval = 60.0        # s between health lines on stderr (and stats writes)
    stats_file = "stats.json"     # default $RUNTIME_DIRECTORY/stats.json; false: none
    state_file = "adapted.toml"   # default $STATE_DIRECTORY/adapted.toml; false: none
    prometheus_file = "rollcan.prom"  # node_exporter textfile collector; default none
    vehicle = "vehicle.toml"      # or an inline [vehicle] table
    [bus]        interface, channel, bitrate, fd, exit_on_error, reopen_min, reopen_max,
                 [bus.kwargs]; no interface: python-can's own configuration, else
                 udp_multicast on this host (schema.DEFAULT_INTERFACE)
    [output_bus] the same keys: where the output frames go (default: [bus])
    [estimator]  rollcan.estimation.EstimatorConfig fields (estimator_config_from_dict)
    [output]     dbc, state_message, warning_message, source_address, priority,
                 state_pgn, warning_pgn, crc_algorithm, data_id, crc_signal, counter_signal
    [inputs.<name>]  one table per estimator input (see `InputMapping`); a file that has an
                     [inputs] table maps exactly the inputs it lists.
    [messages.<name>]  period, timeout, counter_signal, max_delta_counter, crc_signal,
                     crc_algorithm, data_id, j1939, source_address shared by every input
                     read from that message (an input may override).
"""

from __future__ import annotations

import ipaddress
import math
import tomllib
from dataclasses import replace
from pathlib import Path
from typing import Any, cast

import can.interfaces
import can.util
import cantools
from cantools.database.can import Database, Message

from rollcan.estimation import estimator_config_from_dict
from rollcan.gateway.adapted_state import state_path_from_config
from rollcan.gateway.checksums import ALGORITHMS, DataId, Field, data_id_kind
from rollcan.gateway.layout import lsb_shift
from rollcan.gateway.schema import (
    DEFAULT_INTERFACE,
    DEFAULT_TIMEOUT_PERIODS,
    FRAME_DATA_ID,
    INPUT_FLAGS,
    STATE_MESSAGE,
    UNITS,
    WARNING_MESSAGE,
    BusConfig,
    GatewayConfig,
    InputMapping,
    OutputConfig,
    default_channel,
)
from rollcan.gateway.stats import paths_from_config
from rollcan.resources import package_data, project_dbc_path
from rollcan.vehicle import (
    ConfigError,
    VehicleParams,
    load_vehicle,
    read_toml,
    vehicle_from_dict,
)

__all__ = [
    "DEFAULT_TIMEOUT_PERIODS",
    "INPUT_FLAGS",
    "STATE_MESSAGE",
    "UNITS",
    "WARNING_MESSAGE",
    "BusConfig",
    "ConfigError",
    "GatewayConfig",
    "InputMapping",
    "OutputConfig",
    "check_channel",
    "check_interface",
    "checksum_field",
    "config_from_dict",
    "crc_byte_index",
    "default_config",
    "describe",
    "load_config",
    "load_database",
    "project_mapping",
    "project_mapping_tables",
    "with_bus",
]

PROJECT_MAPPING = "mappings/rollcan.toml"
"""The built-in mapping for the project DBC, under rollcan/data/."""

_TOP_KEYS = {
    "dbc",
    "rate_hz",
    "health_interval",
    "vehicle",
    "bus",
    "output_bus",
    "estimator",
    "output",
    "inputs",
    "messages",
    "stats_file",
    "prometheus_file",
    "state_file",
}
_MESSAGE_KEYS = {
    "period",
    "timeout",
    "counter_signal",
    "max_delta_counter",
    "crc_signal",
    "crc_algorithm",
    "data_id",
    "j1939",
    "source_address",
}
_BUS_KEYS = {
    "interface",
    "channel",
    "bitrate",
    "fd",
    "kwargs",
    "reopen_min",
    "reopen_max",
    "exit_on_error",
}
_OUTPUT_KEYS = {
    "dbc",
    "state_message",
    "warning_message",
    "source_address",
    "priority",
    "state_pgn",
    "warning_pgn",
    "crc_algorithm",
    "data_id",
    "crc_signal",
    "counter_signal",
}
_INPUT_KEYS = _MESSAGE_KEYS | {
    "message",
    "signal",
    "scale",
    "offset",
    "unit",
    "per_steering_ratio",
    "valid_signal",
    "mux",
    "range_check",
    "sign_signal",
}


def decode_numbers(message: Message, data: bytes | bytearray) -> dict[str, float]:
    """cantools' decode of a payload of `message` (not a container), scaled, without
    choices: every value a number (an int where the signal's raw and scale are)."""
    decoded = message.decode(bytes(data), decode_choices=False, scaling=True)
    if not isinstance(decoded, dict):
        raise ValueError(f"{message.name}: a container message (not decoded)")
    return cast("dict[str, float]", decoded)  # no choices: ints and floats only


def load_database(path: Path, source: str = "dbc", notes: list[str] | None = None) -> Database:
    """Parse a DBC (or any format cantools reads), as a ConfigError if it cannot.

    Strictly first; real cars' DBCs often have overlapping signals in messages rollcan
    never reads, so a file that fails only the strict checks is loaded without them
    (what they found is appended to `notes`) and the mapped messages are checked one by
    one (`config_from_dict`).
    """
    try:
        db = cantools.database.load_file(str(path), strict=True)
    except FileNotFoundError:
        raise ConfigError(f"{source}: {path}: no such file") from None
    except Exception as strict_error:  # cantools raises several parser types
        try:
            db = cantools.database.load_file(str(path), strict=False)
        except Exception as exc:
            raise ConfigError(f"{source}: {path}: cannot parse: {exc}") from None
        if notes is not None:
            notes.append(f"{path}: loaded without cantools' strict checks: {strict_error}")
    if not isinstance(db, Database):
        raise ConfigError(f"{source}: {path}: not a CAN database")
    return db


def default_config() -> GatewayConfig:
    """The no-config setup: udp_multicast on this host, project DBC, default vehicle,
    default mapping."""
    return config_from_dict({}, "<defaults>", base_dir=Path.cwd())


def load_config(path: str | Path | None) -> GatewayConfig:
    """Load and validate a config file; None gives `default_config()`."""
    if path is None:
        return default_config()
    path = Path(path)
    return config_from_dict(read_toml(path), str(path), base_dir=path.parent)


def project_mapping() -> dict[str, Any]:
    """The built-in mapping for the project DBC: its [messages] and [inputs] tables."""
    with open(package_data() / PROJECT_MAPPING, "rb") as f:
        return tomllib.load(f)


def project_mapping_tables() -> dict[str, dict[str, Any]]:
    """The built-in [inputs] tables for the project DBC, each with its message's checks."""
    mapping = project_mapping()
    shared = mapping.get("messages", {})
    return {
        name: {**shared.get(table["message"], {}), **table}
        for name, table in mapping["inputs"].items()
    }


def config_from_dict(data: dict[str, Any], source: str, base_dir: Path) -> GatewayConfig:
    """Build and validate a config from a parsed TOML document (paths relative to base_dir)."""
    _check_keys(data, _TOP_KEYS, source, "")
    dbc = _path(data.get("dbc"), base_dir, source, "dbc") or project_dbc_path()
    notes: list[str] = []
    db = load_database(dbc, f"{source}: dbc", notes)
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
    output, output_db = _output(data.get("output", {}), base_dir, source)
    shared = data.get("messages", {})
    if not isinstance(shared, dict) or not all(isinstance(t, dict) for t in shared.values()):
        raise ConfigError(f"{source}: messages: must be a table of tables")
    if "inputs" in data:
        tables = data["inputs"]
        if not isinstance(tables, dict):
            raise ConfigError(f"{source}: inputs: must be a table of tables")
        if not tables:
            raise ConfigError(
                f"{source}: inputs: maps no input; map at least one of {', '.join(INPUT_FLAGS)}"
            )
    elif dbc.resolve() == project_dbc_path().resolve():
        mapping = project_mapping()
        tables = mapping["inputs"]
        # A [messages.NAME] table of the file changes the built-in one key by key (a file
        # that sets only max_delta_counter keeps the built-in counter and checksum).
        builtin = mapping.get("messages", {})
        shared = {n: {**builtin.get(n, {}), **shared.get(n, {})} for n in {*builtin, *shared}}
    else:
        raise ConfigError(f"{source}: inputs: required when dbc is not the project DBC")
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
    _check_strictly(db, {m.message for m in inputs}, source)
    fd_used = any(_is_fd(db.get_message_by_name(m.message)) for m in inputs) or any(
        _is_fd(output_db.get_message_by_name(name))
        for name in (output.state_message, output.warning_message)
    )
    bus = _bus(data.get("bus", {}), source, "bus", fd_used)
    output_bus = None
    if "output_bus" in data:
        output_bus = _bus(data["output_bus"], source, "output_bus", fd_used)
    _check_own_frames(output, output_db, inputs, db, bus, output_bus, source)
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
        state_file=state_path_from_config(data, base_dir, source),
        prometheus_file=prometheus_file,
        output_bus=output_bus,
        dbc_notes=tuple(notes),
    )


def _is_fd(message: Message) -> bool:
    """A CAN FD message: marked so in the DBC, or longer than a classical frame."""
    return bool(message.is_fd) or message.length > 8


def with_bus(config: GatewayConfig, **overrides: Any) -> GatewayConfig:
    """A copy with some [bus] values replaced (command-line overrides); None keeps a value.

    A new interface whose channel is not given takes its own default channel where the
    running one was at its interface's default (`--interface virtual`: "rollcan"). An
    interface or channel that puts [bus] where [output_bus] is gets the check of
    `config_from_dict` again: the output IDs must not be mapped inputs there either."""
    changes = {k: v for k, v in overrides.items() if v is not None}
    if "interface" in changes:
        check_interface(changes["interface"], "--interface")
        if "channel" not in changes and config.bus.channel == default_channel(config.bus.interface):
            changes["channel"] = default_channel(changes["interface"])  # not named: its default
    if "interface" in changes or "channel" in changes:
        changes["origin"] = "command line"
    bus = replace(config.bus, **changes)
    if "interface" in changes or "channel" in changes:
        check_channel(bus.interface, bus.channel, "--channel")
    if config.output_bus is not None and _same_bus(bus, config.output_bus):
        _check_own_frames(
            config.output,
            load_database(config.output.dbc, f"{config.source}: output.dbc"),
            config.inputs,
            load_database(config.dbc, f"{config.source}: dbc"),
            bus,
            config.output_bus,
            f"{config.source} (with --interface/--channel)",
        )
    return replace(config, bus=bus)


def _same_bus(bus: BusConfig, other: BusConfig | None) -> bool:
    """True if `other` (an [output_bus], None: none) is the bus `bus` is: the same
    python-can interface and channel."""
    return other is None or (
        other.interface == bus.interface and str(other.channel) == str(bus.channel)
    )


def output_ids(output: OutputConfig, output_db: Database) -> list[tuple[str, int, bool]]:
    """(what, arbitration ID, extended) of every frame rollcan sends: the state and warning
    frames and, where the output DBC has it, the road frame, with the IDs
    rollcan.gateway.output_encoder gives them (J1939 keys applied)."""
    from rollcan.gateway.counts import Counts  # the encoder imports this module
    from rollcan.gateway.output_encoder import OutputEncoder

    encoder = OutputEncoder(output_db, output, Counts())
    outs = [
        (f"output.state_message = {output.state_message!r}", encoder.state),
        (f"output.warning_message = {output.warning_message!r}", encoder.warning),
    ]
    if encoder.road is not None:
        outs.append((f"output.dbc's {encoder.road.message.name}", encoder.road))
    return [(what, out.frame_id, bool(out.is_extended_id)) for what, out in outs]


def _check_own_frames(
    output: OutputConfig,
    output_db: Database,
    inputs: tuple[InputMapping, ...],
    db: Database,
    bus: BusConfig,
    output_bus: BusConfig | None,
    source: str,
) -> None:
    """ConfigError if an output frame, sent on the bus the inputs are read from, would be
    taken for a mapped input message (by its ID, or a J1939 input's PGN and source
    address, as rollcan.gateway.input_decoder matches them): the gateway would decode its
    own frames as its inputs."""
    from rollcan.gateway.message_state import j1939_pgn  # it imports this module

    if not _same_bus(bus, output_bus):
        return
    where = "no [output_bus]: the outputs go on [bus]"
    if output_bus is not None:
        where = f"[output_bus] is [bus] ({bus.interface} channel {bus.channel})"
    for sent, frame_id, extended in output_ids(output, output_db):
        for m in inputs:
            message = db.get_message_by_name(m.message)
            if m.j1939:
                hit = (
                    extended
                    and j1939_pgn(frame_id) == j1939_pgn(message.frame_id)
                    and m.source_address in (None, frame_id & 0xFF)
                )
                what = f"ID 0x{message.frame_id:X}, read as J1939 PGN 0x{j1939_pgn(frame_id):X}"
                what += "" if m.source_address is None else f" from {m.source_address}"
            else:
                hit = (frame_id, extended) == (message.frame_id, bool(message.is_extended_frame))
                what = f"ID 0x{message.frame_id:X}"
            if hit:
                raise ConfigError(
                    f"{source}: {sent} (ID 0x{frame_id:X}) collides with "
                    f"inputs.{m.name}.message = {m.message!r} ({what}) "
                    f"on the same bus ({where}): the gateway would decode its own frames "
                    "as input; give the output message another ID, or send it on an "
                    "[output_bus] of its own"
                )


def check_interface(name: str, where: str) -> None:
    """ConfigError unless python-can knows interface `name` (plugins included).

    An unknown name would fail at every reopen, for ever; it is a config error instead.
    """
    if name not in can.interfaces.VALID_INTERFACES:
        raise ConfigError(
            f"{where} = {name!r}: no such python-can interface; known: "
            f"{', '.join(sorted(can.interfaces.VALID_INTERFACES))}"
        )


def check_channel(interface: str, channel: str | int, where: str) -> None:
    """ConfigError if `channel` cannot be one of `interface`'s: udp_multicast's is an IP
    multicast address (a channel named for the virtual bus, with no interface, is not)."""
    if interface != "udp_multicast":
        return
    try:
        multicast = ipaddress.ip_address(str(channel)).is_multicast
    except ValueError:
        multicast = False
    if not multicast:
        raise ConfigError(
            f"{where} = {channel!r}: udp_multicast's channel is an IP multicast group "
            f"(default {default_channel(interface)}; IPv6 ff11:: groups stay on the host); "
            "python-can's in-process bus is interface virtual"
        )


def _describe_bus(label: str, bus: BusConfig) -> str:
    return (
        f"{label:<8} interface={bus.interface} channel={bus.channel} bitrate={bus.bitrate} "
        f"fd={bus.fd} kwargs={bus.interface_kwargs()} exit_on_error={bus.exit_on_error} "
        f"(from {bus.origin})"
    )


def _adaptation_line(config: GatewayConfig) -> str:
    if not config.estimator.adapt:
        return "off ([estimator] adapt = false)"
    has_gyro = any(m.name == "roll_rate" for m in config.inputs)
    what = (
        "roll model and sensor biases"
        if has_gyro
        else "accelerometer bias only (no roll-rate sensor: the roll model cannot be learnt)"
    )
    return f"{what}; state file {config.state_file or 'none'}"


def _data_id_text(did: DataId | str) -> str:
    if did == FRAME_DATA_ID:
        return "frame ID & 0xFF"
    if isinstance(did, tuple):
        return ",".join(map(str, did))
    return "none" if did is None else str(did)


def describe(config: GatewayConfig) -> str:
    """A human-readable summary of the resolved config, as `rollcan check-config` prints."""
    out = config.output
    j1939 = ""
    if out.j1939:
        j1939 = (
            f" as J1939 source_address={out.source_address} priority={out.priority} "
            f"state_pgn={out.state_pgn} warning_pgn={out.warning_pgn}"
        )
    lines = [
        f"config   {config.source}",
        f"dbc      {config.dbc}",
        *(f"note     {note}" for note in config.dbc_notes),
        _describe_bus("bus", config.bus),
        _describe_bus("out bus", config.output_bus) if config.output_bus else "out bus  = bus",
        f"loop     {config.rate_hz:g} Hz, health line every {config.health_interval:g} s",
        f"stats    {config.stats_file or 'none'}, prometheus {config.prometheus_file or 'none'}",
        f"vehicle  {config.vehicle.name} (steering ratio {config.vehicle.steering_ratio:g})",
        f"adapt    {_adaptation_line(config)}",
        f"output   {out.state_message}, {out.warning_message} from {out.dbc}{j1939}",
        f"         crc={out.crc_signal}:{out.crc_algorithm}:data_id={_data_id_text(out.data_id)} "
        f"counter={out.counter_signal}",
        "inputs   SI = value * scale + offset",
    ]
    mapped = {m.name: m for m in config.inputs}
    for name in INPUT_FLAGS:
        m = mapped.get(name)
        if m is None:
            lines.append(f"  {name:<9} (not mapped: never valid)")
            continue
        did_text = _data_id_text(m.data_id)
        checks = [
            f"mux={m.mux}" if m.mux is not None else "",
            "j1939" if m.j1939 else "",
            f"source_address={m.source_address}" if m.source_address is not None else "",
            f"valid={m.valid_signal}" if m.valid_signal else "",
            f"counter={m.counter_signal}:max_delta={m.max_delta_counter}"
            if m.counter_signal
            else "",
            f"crc={m.crc_signal}:{m.crc_algorithm}:data_id={did_text}" if m.crc_signal else "",
            "range_check=false" if not m.range_check else "",
            f"sign={m.sign_signal}" if m.sign_signal else "",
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


def _integer(
    table: dict[str, Any], key: str, source: str, prefix: str, lo: int, hi: int
) -> int | None:
    value = table.get(key)
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise ConfigError(
            f"{source}: {prefix}.{key} = {value!r}: must be an integer in [{lo}, {hi}]"
        )
    return value


def _bool(
    table: dict[str, Any], key: str, default: bool | None, source: str, prefix: str
) -> bool | None:
    value = table.get(key, default)
    if value is not None and not isinstance(value, bool):
        raise ConfigError(f"{source}: {prefix}.{key} = {value!r}: must be true/false")
    return value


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


def python_can_settings() -> dict[str, Any]:
    """python-can's own configuration (CAN_INTERFACE, CAN_CHANNEL, CAN_BITRATE, can.ini)."""
    try:
        return dict(can.util.load_config())
    except Exception:  # a malformed can.ini: python-can would refuse it the same way
        return {}


def _bus(table: Any, source: str, key: str, fd_used: bool) -> BusConfig:
    if not isinstance(table, dict):
        raise ConfigError(f"{source}: {key}: must be a table")
    _check_keys(table, _BUS_KEYS, source, key)
    interface = _string(table, "interface", source, key)
    channel = table.get("channel")
    bitrate = table.get("bitrate")
    origin = "config"
    if interface is None:
        # rollcan's config names no interface: python-can's own configuration decides,
        # as it would for any python-can tool; without one, udp_multicast on this host.
        settings = python_can_settings()
        if settings.get("interface"):
            interface, origin = str(settings["interface"]), "python-can"
            channel = settings.get("channel") if channel is None else channel
            bitrate = settings.get("bitrate") if bitrate is None else bitrate
        else:
            interface, origin = DEFAULT_INTERFACE, "default"
    check_interface(interface, f"{source}: {key}.interface")
    if channel is None:
        channel = default_channel(interface)
    if not isinstance(channel, str | int) or isinstance(channel, bool):
        raise ConfigError(f"{source}: {key}.channel = {channel!r}: must be a string or integer")
    check_channel(interface, channel, f"{source}: {key}.channel")
    if bitrate is not None and (
        isinstance(bitrate, bool) or not isinstance(bitrate, int) or not 1 <= bitrate <= 8_000_000
    ):
        raise ConfigError(f"{source}: {key}.bitrate = {bitrate!r}: must be an integer in [1, 8e6]")
    kwargs = table.get("kwargs", {})
    if not isinstance(kwargs, dict):
        raise ConfigError(f"{source}: {key}.kwargs: must be a table")
    lo = _number(table, "reopen_min", 0.1, source, key, lo=0.001, hi=60.0)
    hi = _number(table, "reopen_max", 10.0, source, key, lo=lo, hi=3600.0)
    exit_on_error = _bool(table, "exit_on_error", False, source, key) is True
    fd = _bool(table, "fd", None, source, key)
    if fd is None and fd_used:
        fd = True
    return BusConfig(interface, channel, bitrate, dict(kwargs), lo, hi, exit_on_error, fd, origin)


def _output(table: Any, base_dir: Path, source: str) -> tuple[OutputConfig, Database]:
    if not isinstance(table, dict):
        raise ConfigError(f"{source}: output: must be a table")
    _check_keys(table, _OUTPUT_KEYS, source, "output")
    dbc = _path(table.get("dbc"), base_dir, source, "output.dbc") or project_dbc_path()
    db = load_database(dbc, f"{source}: output.dbc")
    state = _string(table, "state_message", source, "output") or STATE_MESSAGE
    warning = _string(table, "warning_message", source, "output") or WARNING_MESSAGE
    defaults = OutputConfig()
    crc_signal = _string(table, "crc_signal", source, "output") or defaults.crc_signal
    counter_signal = _string(table, "counter_signal", source, "output") or defaults.counter_signal
    algorithm = table.get("crc_algorithm", defaults.crc_algorithm)
    draft = OutputConfig(
        dbc,
        state,
        warning,
        crc_algorithm=algorithm,
        crc_signal=crc_signal,
        counter_signal=counter_signal,
    )
    reference = load_database(project_dbc_path(), "project dbc")
    data_id: DataId | str = FRAME_DATA_ID
    for key, name, ref in (
        ("state_message", state, STATE_MESSAGE),
        ("warning_message", warning, WARNING_MESSAGE),
    ):
        message = _message(db, name, source, f"output.{key}")
        crc, counter = draft.signal_names(name)
        # The encoder fills the project's signal names, and the checksum and counter.
        needed = {s.name for s in reference.get_message_by_name(ref).signals}
        needed -= set(defaults.signal_names(ref))
        missing = sorted((needed | {crc, counter}) - {s.name for s in message.signals})
        if missing:
            raise ConfigError(f"{source}: output.{key} = {name!r}: lacks signals {missing}")
        prefix = f"output ({name})"
        sig = message.get_signal_by_name(counter)
        if sig.is_signed or sig.scale != 1 or sig.offset != 0 or not 1 <= sig.length <= 16:
            raise ConfigError(
                f"{source}: {prefix}.counter_signal = {counter!r}: must be an unsigned raw "
                "integer of 1..16 bits"
            )
        checks = {"crc_signal": crc, "crc_algorithm": algorithm, "data_id": table.get("data_id")}
        _, _, resolved = _checksum(message, checks, counter, source, prefix)
        if "data_id" in table or ALGORITHMS[algorithm].default_data_id != "frame":
            data_id = resolved
    output = replace(
        draft,
        data_id=data_id,
        source_address=_integer(table, "source_address", source, "output", 0, 253),
        priority=_integer(table, "priority", source, "output", 0, 7),
        state_pgn=_integer(table, "state_pgn", source, "output", 0, 0x3FFFF),
        warning_pgn=_integer(table, "warning_pgn", source, "output", 0, 0x3FFFF),
    )
    return output, db


def _message(db: Database, name: Any, source: str, key: str) -> Message:
    """The message `name` of `db`; an AUTOSAR container, or a PDU inside one, is refused.

    A container frame carries a varying set of PDUs, each behind its own header (ID and
    length), so the frame has no fixed length, checksum, counter or layout, and one frame
    would be many receive states and many counts. rollcan's rules are one message per
    frame (docs/gateway.md, "Container messages").
    """
    if not isinstance(name, str):
        raise ConfigError(f"{source}: {key} = {name!r}: must be a message name (a string)")
    try:
        message = db.get_message_by_name(name)
    except KeyError:
        for container in db.messages:
            if any(c.name == name for c in container.contained_messages or ()):
                raise ConfigError(
                    f"{source}: {key} = {name!r}: a PDU inside the AUTOSAR container "
                    f"{container.name}; container messages are not supported (a frame of "
                    "them has no fixed layout, length, checksum or counter): map a plain "
                    "message"
                ) from None
        known = ", ".join(sorted(m.name for m in db.messages))
        raise ConfigError(f"{source}: {key} = {name!r}: no such message; known: {known}") from None
    if message.is_container:
        pdus = ", ".join(c.name for c in message.contained_messages or ())
        raise ConfigError(
            f"{source}: {key} = {name!r}: an AUTOSAR container (of {pdus or 'no PDU'}); "
            "container messages are not supported (a frame of them has no fixed layout, "
            "length, checksum or counter): map a plain message"
        )
    return message


def _signal_name(
    message: Message, table: dict[str, Any], key: str, source: str, prefix: str
) -> str | None:
    name = _string(table, key, source, prefix)
    if name is None:
        return None
    if name not in {s.name for s in message.signals}:
        known = ", ".join(s.name for s in message.signals)
        raise ConfigError(
            f"{source}: {prefix}.{key} = {name!r}: no such signal in {message.name}; known: {known}"
        )
    return name


def _mux(
    message: Message, signal: str, table: dict[str, Any], source: str, prefix: str
) -> int | None:
    """The multiplexer value that carries `signal` (None: the message is not multiplexed)."""
    mux = _integer(table, "mux", source, prefix, 0, 2**32 - 1)
    sig = message.get_signal_by_name(signal)
    ids = sig.multiplexer_ids
    if not message.is_multiplexed() or not ids:
        if mux is not None:
            raise ConfigError(
                f"{source}: {prefix}.mux = {mux}: {message.name}.{signal} is not multiplexed"
            )
        return None
    selector = sig.multiplexer_signal
    if selector is None:
        raise ConfigError(
            f"{source}: {prefix}.signal = {signal!r}: has multiplexer values but no "
            "multiplexer signal"
        )
    if message.get_signal_by_name(selector).multiplexer_ids:
        raise ConfigError(
            f"{source}: {prefix}.signal = {signal!r}: nested multiplexing is not supported"
        )
    if mux is None or mux not in ids:
        raise ConfigError(
            f"{source}: {prefix}.mux = {mux!r}: {message.name}.{signal} is sent with "
            f"multiplexer {sig.multiplexer_signal} in {sorted(ids)}; name one"
        )
    return mux


def _data_id(value: Any, message: Message, algorithm: str, source: str, prefix: str) -> DataId:
    spec = ALGORITHMS[algorithm]
    allowed = sorted(spec.data_id)
    where = f"{source}: {prefix}.data_id = {value!r}"
    if value is None:
        if spec.default_data_id == "frame":
            return message.frame_id & 0xFF  # the project's convention (see e2e.py)
        if "none" in spec.data_id:
            return None
        raise ConfigError(f"{where}: {algorithm} needs a data ID ({', '.join(allowed)})")
    if value == "none":
        result: DataId = None
    elif isinstance(value, list):
        if len(value) != 16 or not all(
            isinstance(v, int) and not isinstance(v, bool) and 0 <= v <= 255 for v in value
        ):
            raise ConfigError(f"{where}: a list must hold 16 integers in [0, 255]")
        result = tuple(value)
    elif isinstance(value, int) and not isinstance(value, bool) and 0 <= value <= 0xFFFF:
        result = value
    else:
        raise ConfigError(f'{where}: must be "none", an integer or a list of 16 integers')
    kind = data_id_kind(result)
    if kind == "byte" and "word" in spec.data_id:
        kind = "word"
    if kind not in spec.data_id:
        raise ConfigError(f"{where}: {algorithm} takes a data ID of kind {', '.join(allowed)}")
    return result


def checksum_field(message: Message, crc_signal: str) -> Field:
    """Where `crc_signal` sits in the payload, for rollcan.gateway.checksums."""
    sig = message.get_signal_by_name(crc_signal)
    return Field(
        lsb_shift(sig, message.length), sig.length, sig.byte_order == "big_endian", message.length
    )


def _checksum(
    message: Message, table: dict[str, Any], counter: str | None, source: str, prefix: str
) -> tuple[str | None, str | None, DataId]:
    crc = _signal_name(message, table, "crc_signal", source, prefix)
    algorithm = table.get("crc_algorithm")
    if crc is None:
        if algorithm is not None or table.get("data_id") is not None:
            raise ConfigError(f"{source}: {prefix}: crc_algorithm/data_id need crc_signal")
        return None, None, None
    if algorithm is None:
        algorithm = "crc8_sae_j1850"
    if not isinstance(algorithm, str) or algorithm not in ALGORITHMS:
        raise ConfigError(
            f"{source}: {prefix}.crc_algorithm = {algorithm!r}: must be one of "
            f"{', '.join(sorted(ALGORITHMS))}"
        )
    spec = ALGORITHMS[algorithm]
    sig = message.get_signal_by_name(crc)
    field = checksum_field(message, crc)
    if sig.is_signed or sig.length != spec.bits or (spec.whole_bytes and field.byte_range is None):
        whole = " of whole bytes" if spec.whole_bytes else ""
        raise ConfigError(
            f"{source}: {prefix}.crc_signal = {crc!r}: {algorithm} needs an unsigned "
            f"{spec.bits}-bit field{whole}"
        )
    if field.shift < 0 or field.shift + field.bits > 8 * message.length:
        raise ConfigError(f"{source}: {prefix}.crc_signal = {crc!r}: not inside the payload")
    data_id = _data_id(table.get("data_id"), message, algorithm, source, prefix)
    needs_counter = spec.needs_counter or isinstance(data_id, tuple)
    if needs_counter and counter is None:
        raise ConfigError(
            f"{source}: {prefix}.crc_algorithm = {algorithm!r}: with this data ID it reads "
            "the alive counter: counter_signal is required"
        )
    return crc, algorithm, data_id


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
    if signal is None:
        raise ConfigError(f"{source}: {prefix}.signal: required")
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
    max_delta = 1
    if counter is not None:
        sig = message.get_signal_by_name(counter)
        if sig.is_signed or sig.scale != 1 or sig.offset != 0 or not 1 <= sig.length <= 16:
            raise ConfigError(
                f"{source}: {prefix}.counter_signal = {counter!r}: must be an unsigned raw "
                "integer of 1..16 bits"
            )
        modulo = 1 << sig.length
        max_delta = _integer(table, "max_delta_counter", source, prefix, 1, modulo - 1) or 1
    elif "max_delta_counter" in table:
        raise ConfigError(f"{source}: {prefix}: max_delta_counter needs counter_signal")
    crc, algorithm, data_id = _checksum(message, table, counter, source, prefix)
    mux = _mux(message, signal, table, source, prefix)
    valid = _signal_name(message, table, "valid_signal", source, prefix)
    sign = _signal_name(message, table, "sign_signal", source, prefix)
    checked = (("valid_signal", valid), ("sign_signal", sign), ("counter_signal", counter))
    for key, other in (*checked, ("crc_signal", crc)):
        ids = message.get_signal_by_name(other).multiplexer_ids if other else None
        if ids and mux not in ids:
            raise ConfigError(
                f"{source}: {prefix}.{key} = {other!r}: sent only with multiplexer values "
                f"{sorted(ids)}, not with this input's mux = {mux}"
            )
    source_address = _integer(table, "source_address", source, prefix, 0, 253)
    j1939 = _bool(table, "j1939", None, source, prefix)
    if j1939 is None:
        j1939 = source_address is not None or message.protocol == "j1939"
    if j1939 and not message.is_extended_frame:
        raise ConfigError(
            f"{source}: {prefix}: j1939 needs a 29-bit message, {message.name} is not"
        )
    if source_address is not None and not j1939:
        raise ConfigError(f"{source}: {prefix}.source_address: needs j1939 = true")
    return InputMapping(
        name=name,
        message=message.name,
        signal=signal,
        scale=scale,
        offset=offset,
        period=period,
        timeout=timeout,
        valid_signal=valid,
        counter_signal=counter,
        crc_signal=crc,
        crc_algorithm=algorithm,
        data_id=data_id,
        max_delta_counter=max_delta,
        mux=mux,
        j1939=bool(j1939),
        source_address=source_address,
        range_check=bool(_bool(table, "range_check", True, source, prefix)),
        sign_signal=sign,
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
        if m.checks != other.checks:
            raise ConfigError(
                f"{source}: inputs.{m.name} and inputs.{other.name} read message {m.message} "
                f"with different counter/CRC/J1939 settings {m.checks} vs {other.checks}"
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


def _check_strictly(db: Database, names: set[str], source: str) -> None:
    """cantools' strict checks (overlapping signals, signals outside the payload) on the
    mapped messages, whatever the rest of the DBC holds."""
    for name in sorted(names):
        message = db.get_message_by_name(name)
        try:
            message.refresh(strict=True)
        except Exception as exc:  # cantools raises its own Error types here
            raise ConfigError(f"{source}: messages.{name}: {exc}") from None
