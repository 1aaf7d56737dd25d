"""The gateway configuration as frozen dataclasses: what `rollcan.gateway.config` loads.

Units: s for times, Hz for rates; an input's `scale` and `offset` take the DBC's physical
value to SI. docs/gateway.md documents every key.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rollcan.estimation import EstimatorConfig
from rollcan.estimation.signals import INPUT_OF_FIELD, Input
from rollcan.gateway.checksums import DataId
from rollcan.resources import project_dbc_path
from rollcan.vehicle import G, VehicleParams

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

FRAME_DATA_ID = "frame"
"""An output data ID that is each message's frame ID & 0xFF."""

DEFAULT_INTERFACE = "udp_multicast"
"""The bus when neither the config nor python-can's own configuration names one: frames
between the processes of one host (run, monitor, any python-can tool), no privileges."""

DEFAULT_CHANNELS: dict[str, str] = {"udp_multicast": "239.74.163.2"}
"""An interface's channel when none is named: python-can's IPv4 group for udp_multicast
(UdpMulticastBus.DEFAULT_GROUP_IPv4); "rollcan" for the others."""

HOST_ONLY_KWARGS: dict[str, dict[str, Any]] = {"udp_multicast": {"hop_limit": 0}}
"""python-can keyword arguments rollcan sets unless [bus.kwargs] names them: udp_multicast's
frames stay on this host (TTL 0; python-can's default of 1 sends them onto the LAN)."""


def default_channel(interface: str) -> str:
    """The channel of `interface` when none is named."""
    return DEFAULT_CHANNELS.get(interface, "rollcan")


STATE_MESSAGE = "ROLLCAN_STATE"
WARNING_MESSAGE = "ROLLCAN_WARNING"


@dataclass(frozen=True, slots=True)
class BusConfig:
    """Which python-can bus to open, and what to do when it fails.

    reopen_min / reopen_max: exponential back-off bounds between reopen attempts, s.
    exit_on_error: exit with status 1 on a bus error instead of reopening.
    fd: open the bus for CAN FD (None: if any mapped or output message is FD).
    origin: where interface and channel came from ("config", "python-can": its own
    configuration, CAN_INTERFACE / CAN_CHANNEL / can.ini, or "default").
    """

    interface: str = DEFAULT_INTERFACE
    channel: str | int = DEFAULT_CHANNELS[DEFAULT_INTERFACE]  # kvaser, ixxat: a number
    bitrate: int | None = None
    kwargs: dict[str, Any] = field(default_factory=dict)
    reopen_min: float = 0.1
    reopen_max: float = 10.0
    exit_on_error: bool = False
    fd: bool | None = None
    origin: str = "default"

    def interface_kwargs(self) -> dict[str, Any]:
        """`kwargs` with the interface's host-only settings it does not name
        (`HOST_ONLY_KWARGS`: udp_multicast's hop_limit 0)."""
        return {**HOST_ONLY_KWARGS.get(self.interface, {}), **self.kwargs}


@dataclass(frozen=True, slots=True)
class InputMapping:
    """Where one estimator input comes from, and how to convert it to SI.

    SI value = DBC physical value * scale + offset (scale already holds `unit` and, for
    `per_steering_ratio`, 1 / steering ratio). period, timeout: s. The checks (valid
    signal: nonzero = valid; alive counter, accepted when it moved by 1 to
    `max_delta_counter`; checksum with a named algorithm and data ID) are per message:
    inputs that share a message must agree on them. `mux`: the multiplexer value whose
    frames carry the signal. `j1939`: matched by PGN (priority and, unless
    `source_address` is given, source address ignored). `range_check`: reject values
    outside the DBC's [min, max] (of the magnitude, with a `sign_signal`).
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
    data_id: DataId = None
    max_delta_counter: int = 1
    mux: int | None = None
    j1939: bool = False
    source_address: int | None = None
    range_check: bool = True
    sign_signal: str | None = None
    """A sign-magnitude value's sign bit (1 = negative), as VW sends angles and rates."""

    @property
    def flag(self) -> Input:
        """This input's bit in `Inputs.valid`."""
        return INPUT_FLAGS[self.name]

    @property
    def checks(self) -> tuple[object, ...]:
        """What inputs of one message must share."""
        return (
            self.counter_signal,
            self.crc_signal,
            self.crc_algorithm,
            self.data_id,
            self.max_delta_counter,
            self.j1939,
            self.source_address,
        )


@dataclass(frozen=True, slots=True)
class OutputConfig:
    """The DBC and message names rollcan encodes its own frames with.

    source_address, priority, state_pgn, warning_pgn: J1939 output IDs (any of them set:
    29-bit IDs priority << 26 | PGN << 8 | source address, the rest from the DBC's ID).
    crc_algorithm, data_id: the checksum of both messages, a name of
    rollcan.gateway.checksums.ALGORITHMS and its data ID (`FRAME_DATA_ID`: each message's
    frame ID & 0xFF, the project's convention). crc_signal, counter_signal: the names of
    the checksum and alive-counter signals, "{message}" standing for the message's name.
    """

    dbc: Path = field(default_factory=project_dbc_path)
    state_message: str = STATE_MESSAGE
    warning_message: str = WARNING_MESSAGE
    source_address: int | None = None
    priority: int | None = None
    state_pgn: int | None = None
    warning_pgn: int | None = None
    crc_algorithm: str = "crc8_sae_j1850"
    data_id: DataId | str = "frame"
    crc_signal: str = "{message}_CRC"
    counter_signal: str = "{message}_COUNTER"

    def data_id_of(self, frame_id: int) -> DataId:
        """The data ID of the output message with DBC frame ID `frame_id`."""
        if isinstance(self.data_id, str):  # FRAME_DATA_ID, the only string the loader allows
            return frame_id & 0xFF
        return self.data_id

    def signal_names(self, message: str) -> tuple[str, str]:
        """(checksum signal, counter signal) of output message `message`."""
        return self.crc_signal.replace("{message}", message), self.counter_signal.replace(
            "{message}", message
        )

    @property
    def j1939(self) -> bool:
        """True if the output IDs are set by J1939 keys."""
        keys = (self.source_address, self.priority, self.state_pgn, self.warning_pgn)
        return any(k is not None for k in keys)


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
    state_file: Path | None = None
    """What the estimators learn of the car, kept across restarts (gateway.adapted_state)."""
    output_bus: BusConfig | None = None
    """Where the output frames go; None: the input bus."""
    dbc_notes: tuple[str, ...] = ()
    """What cantools' strict load found in the DBC outside the mapped messages."""

    @property
    def period(self) -> float:
        """Loop period, s."""
        return 1.0 / self.rate_hz
