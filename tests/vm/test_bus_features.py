"""Multiplexed, J1939 and CAN FD inputs and two buses on real SocketCAN (vcan0, vcan1).

The frames come from can-utils' cansend and candump records the bus, so the kernel's own
filters and CAN FD handling are what is tested: rollcan's J1939 filter passes a PGN from
any priority but only the mapped source address, an FD frame with bit-rate switch keeps
its 16 bytes, a multiplexer value no input reads is counted. The two-bus case runs
`rollcan run` with its inputs on vcan0 and its frames, CAN FD with a maker's CRC-16, on
vcan1. Only counts, values and flags are compared: the emulated guest's timing is not.
"""

from __future__ import annotations

import itertools
from collections import Counter
from collections.abc import Iterator
from pathlib import Path

import can
import pytest

from rollcan.estimation.signals import ALL_INPUTS, Inputs
from rollcan.gateway.checksums import bind
from rollcan.gateway.config import checksum_field, config_from_dict, load_config, load_database
from rollcan.gateway.counts import Reject
from rollcan.gateway.input_frame_encoder import InputFrameEncoder
from rollcan.gateway.step import Gateway
from tests.gateway.features_car import DBC, MAPPING
from tests.gateway.maker_layouts import LAYOUTS, maker_dbc, output_keys
from tests.vm.canbus import (
    CHANNEL,
    Candump,
    cansend,
    cansend_text,
    ensure_link_up,
    ip_link,
    open_bus,
    set_mtu,
)
from tests.vm.daemon import STATE_ID, WARNING_ID, Daemon
from tests.vm.scenario import write_gateway_config

OUTPUT_CHANNEL = "vcan1"
ROUNDS = 3


@pytest.fixture
def fd_links() -> Iterator[None]:
    """vcan0 and vcan1 with the CAN FD MTU (72), put back to classical (16) after."""
    ensure_link_up(OUTPUT_CHANNEL)
    for channel in (CHANNEL, OUTPUT_CHANNEL):
        set_mtu(72, channel)
    yield
    for channel in (CHANNEL, OUTPUT_CHANNEL):
        set_mtu(16, channel)
    ip_link("delete", OUTPUT_CHANNEL)


def _recv_all(bus: can.BusABC, quiet: float = 3.0) -> list[can.Message]:
    frames = []
    while (msg := bus.recv(timeout=quiet)) is not None:
        frames.append(msg)
    return frames


def _with_id(msg: can.Message, arbitration_id: int) -> can.Message:
    return can.Message(
        arbitration_id=arbitration_id,
        is_extended_id=msg.is_extended_id,
        is_fd=msg.is_fd,
        bitrate_switch=msg.bitrate_switch,
        data=msg.data,
    )


def _features_inputs() -> Inputs:
    return Inputs(roll_rate=0.1, yaw_rate=0.2, ay_m=1.5, wheel_fl=10.0, wheel_fr=10.5)


def test_mux_j1939_and_fd_inputs_from_cansend_through_the_kernel_filters(
    tmp_path: Path, artefacts: Path, fd_links: None
) -> None:
    (tmp_path / "car.dbc").write_text(DBC)
    data = {"dbc": "car.dbc", "bus": {"interface": "socketcan", "channel": CHANNEL}, **MAPPING}
    config = config_from_dict(data, "test", base_dir=tmp_path)
    gw = Gateway(config)
    encoder = InputFrameEncoder(load_database(config.dbc), config.inputs)
    inputs = _features_inputs()
    inputs.valid = ALL_INPUTS
    sent: list[can.Message] = []
    for _ in range(ROUNDS):
        vdc2 = encoder.encode(inputs, 0.0, "VDC2")
        sent += [
            encoder.encode(inputs, 0.0, "IMU_MUX", 0),
            encoder.encode(inputs, 0.0, "IMU_MUX", 1),  # PitchRate: no input reads it
            vdc2,
            _with_id(vdc2, (vdc2.arbitration_id & ~0xFF) | 0x21),  # another sender
            encoder.encode(inputs, 0.0, "WHEELS_FD"),
        ]
    other_priority = _with_id(vdc2, (vdc2.arbitration_id & ~(7 << 26)) | (3 << 26))
    fd_on_classical = can.Message(arbitration_id=0x300, is_extended_id=False, is_fd=True,
                                  bitrate_switch=True, data=bytes(8))  # fmt: skip
    unrelated = can.Message(arbitration_id=0x123, is_extended_id=False, data=b"\x01")
    sent += [other_priority, fd_on_classical, unrelated]
    assert config.bus.fd is True

    with (
        Candump(artefacts / "vcan0.log") as dump,
        open_bus(fd=True, can_filters=gw.can_filters()) as bus,
    ):
        for msg in sent:
            cansend(cansend_text(msg))
        got = _recv_all(bus)
        dump.stop()
        on_bus = dump.frames()

    # Everything went out on the wire, FD frames as FD with their 16 bytes ...
    assert len(on_bus) == len(sent)
    wheels = [f for f in on_bus if f.arbitration_id == 0x400]
    assert len(wheels) == ROUNDS
    assert all(f.is_fd and f.bitrate_switch and len(f.data) == 16 for f in wheels)
    # ... and the kernel passed rollcan only the mapped IDs: not the other sender, not 0x123.
    other_sender = (vdc2.arbitration_id & ~0xFF) | 0x21
    assert [f.arbitration_id for f in got] == [
        m.arbitration_id for m in sent if m.arbitration_id not in (other_sender, 0x123)
    ]

    values: dict[str, list[float]] = {}
    for msg in got:
        for name, value, _valid in gw.decoder.decode(msg, msg.timestamp):
            values.setdefault(name, []).append(value)
    counts = gw.counts
    assert counts.received == len(got)
    assert counts.decoded_by_message == {"IMU_MUX": ROUNDS, "VDC2": ROUNDS + 1, "WHEELS_FD": ROUNDS}
    assert counts.ignored_mux == {"IMU_MUX": ROUNDS}
    assert counts.ignored == ROUNDS  # the unmapped page only: the kernel dropped the rest
    assert counts.rejected == {Reject.FD_NOT_MAPPED: 1}
    expected = {"roll_rate": 0.1, "yaw_rate": 0.2, "ay_m": 1.5, "wheel_fl": 10.0, "wheel_fr": 10.5}
    assert set(values) == set(expected)
    for name, value in expected.items():
        assert values[name] == pytest.approx([value] * len(values[name]), abs=3e-3), name


def test_two_buses_inputs_on_vcan0_outputs_as_can_fd_on_vcan1(
    tmp_path: Path, artefacts: Path, fd_links: None
) -> None:
    layout = LAYOUTS["hyundai_canfd"]
    dbc = maker_dbc(layout, tmp_path)
    path = write_gateway_config(tmp_path / "rollcan.toml", rate_hz=10.0, health_interval=1.0)
    keys = output_keys(layout, dbc)
    text = path.read_text() + '\n[output_bus]\ninterface = "socketcan"\n'
    text += f'channel = "{OUTPUT_CHANNEL}"\n\n[output]\n'
    text += "".join(f'{key} = "{value}"\n' for key, value in keys.items())
    path.write_text(text)
    config = load_config(path)
    assert config.output_bus is not None and config.output_bus.fd is True

    project = load_config(None)
    encoder = InputFrameEncoder(load_database(project.dbc), project.inputs)
    inputs = Inputs(delta_f=0.01, wheel_fl=15.0, wheel_fr=15.0, wheel_rl=15.0, wheel_rr=15.0,
                    yaw_rate=0.1, ay_m=1.5, ax_m=0.0, roll_rate=0.0, valid=ALL_INPUTS)  # fmt: skip
    frames = [f for _ in range(ROUNDS) for f in encoder.encode_all(inputs, 0.0)]

    daemon = Daemon(path, artefacts / "daemon.log", tmp_path / "stats.json", OUTPUT_CHANNEL)
    try:
        with (
            Candump(artefacts / "vcan0.log") as in_dump,
            Candump(artefacts / "vcan1.log", channel=OUTPUT_CHANNEL) as out_dump,
        ):
            daemon.start()
            with open_bus() as bus:
                for frame in frames:
                    bus.send(frame)
            cansend("123#01", channel=OUTPUT_CHANNEL)  # someone else on the output bus
            health = daemon.next_health(timeout=120.0)
            in_dump.stop()
            out_dump.stop()
        status, _ = daemon.terminate(timeout=60.0)
    finally:
        daemon.kill()
    assert status == 0, daemon.tail()

    assert health.decoded == len(frames) and health.rejected == Counter()
    assert health.decoded_by_message == Counter({name: ROUNDS for name in encoder.messages})
    assert health.output_bus_received >= 1  # the 0x123 (and candump's marker)
    ours = (STATE_ID, WARNING_ID)
    assert not [f for f in in_dump.frames() if f.arbitration_id in ours]
    outputs = [f for f in out_dump.frames() if f.arbitration_id in ours]
    assert len(outputs) >= 2 * 5
    db = load_database(dbc)
    for frame_id in ours:
        message = db.get_message_by_frame_id(frame_id)
        check = bind(layout.algorithm, frame_id, checksum_field(message, "CHECKSUM"), None)
        mine = [f for f in outputs if f.arbitration_id == frame_id]
        assert all(f.is_fd and f.bitrate_switch and len(f.data) == 16 for f in mine)
        assert all(check.ok(f.data, 0) for f in mine)
        counters = [message.decode(f.data)["COUNTER"] for f in mine]
        assert all((b - a) % 256 == 1 for a, b in itertools.pairwise(counters))
