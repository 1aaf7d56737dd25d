"""Multiplexed, J1939 and CAN FD inputs, python-can's own configuration, two buses: on a
real DBC parsed by cantools and python-can's virtual bus."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import can
import pytest
from crccheck.crc import Crc8SaeJ1850

from rollcan.cli import main
from rollcan.estimation.signals import Input, Inputs
from rollcan.gateway.config import config_from_dict, load_database
from rollcan.gateway.counts import Reject
from rollcan.gateway.daemon import Daemon
from rollcan.gateway.input_frame_encoder import InputFrameEncoder
from rollcan.gateway.message_state import j1939_pgn
from rollcan.gateway.step import Gateway
from tests.gateway.features_car import DBC, MAPPING
from tests.gateway.maker_layouts import LAYOUTS, maker_dbc, output_keys


@pytest.fixture
def config(tmp_path: Path):
    (tmp_path / "car.dbc").write_text(DBC)
    return config_from_dict({"dbc": "car.dbc", **MAPPING}, "test", base_dir=tmp_path)


def _inputs() -> Inputs:
    inputs = Inputs(roll_rate=0.1, yaw_rate=0.2, ay_m=1.5, wheel_fl=10.0, wheel_fr=10.5)
    inputs.valid = Input(0x1FF)
    return inputs


def _pitch_frame(db, counter: int) -> can.Message:
    """A frame of the multiplexer value no input reads, its CRC right."""
    from rollcan.gateway.checksums import Field, bind

    message = db.get_message_by_name("IMU_MUX")
    data = message.encode({"Page": 1, "Counter": counter, "PitchRate": 5.0, "Crc": 0})
    p = bind("crc8_sae_j1850", message.frame_id, Field(56, 8, False, 8), None)
    return can.Message(arbitration_id=message.frame_id, is_extended_id=False, data=p.apply(data, 0))


def test_mux_j1939_and_fd_inputs(config) -> None:
    db = load_database(config.dbc)
    assert config.bus.fd is True  # a mapped message is CAN FD
    gw = Gateway(config)
    encoder = InputFrameEncoder(db, config.inputs)
    t, frames = 0.0, []
    for k in range(20):
        t = k * 0.01
        for f in encoder.encode_all(_inputs(), t):
            frames.append(f)
        frames.append(_pitch_frame(db, (2 * k + 1) % 16))  # interleaved with mux 0
    # encode_all sends the mux-0 frame with counter k; re-number so the two pages share one
    # counter sequence as an ECU sends them.
    mux = [f for f in frames if f.arbitration_id == 768 and f.data[0] & 0xF == 0]
    for k, f in enumerate(mux):
        f.data = (
            InputFrameEncoder(db, config.inputs)
            .protection("IMU_MUX")
            .apply(bytes([(f.data[0] & 0x0F) | ((2 * k % 16) << 4)]) + bytes(f.data[1:]), 0)
        )
    for f in frames:
        gw.on_frame(f, t)
    counts = gw.counts
    assert counts.rejected == {}
    assert counts.ignored_mux == {"IMU_MUX": 20}
    assert counts.decoded_by_message == {"IMU_MUX": 20, "VDC2": 20, "WHEELS_FD": 20}
    fd = [f for f in frames if f.arbitration_id == 1024]
    assert all(f.is_fd and len(f.data) == 16 for f in fd)

    # J1939: another source address is not this input; another priority is.
    vdc2 = next(f for f in frames if f.is_extended_id)
    other_sa = can.Message(arbitration_id=(vdc2.arbitration_id & ~0xFF) | 0x21, data=vdc2.data)
    other_priority = can.Message(
        arbitration_id=(vdc2.arbitration_id & ~(7 << 26)) | (3 << 26), data=vdc2.data
    )
    before = counts.decoded_by_message["VDC2"]
    gw.on_frame(other_sa, t + 1)
    gw.on_frame(other_priority, t + 1)
    assert counts.decoded_by_message["VDC2"] == before + 1
    assert counts.ignored == 20 + 1
    # The kernel filter passes any priority of the PGN from source 0x0B only.
    (j1939,) = [f for f in gw.can_filters() if f["extended"]]
    assert j1939["can_mask"] == 0x3FFFFFF and j1939["can_id"] & 0xFF == 0x0B

    # A classical frame on the FD message is the wrong length; FD on a classical one is refused.
    gw.on_frame(can.Message(arbitration_id=1024, is_extended_id=False, data=bytes(8)), t + 2)
    gw.on_frame(
        can.Message(arbitration_id=768, is_extended_id=False, is_fd=True, data=bytes(8)), t + 2
    )
    assert counts.rejected == {Reject.DLC: 1, Reject.FD_NOT_MAPPED: 1}


def test_python_can_configuration_is_used_when_the_config_names_no_interface(
    monkeypatch, tmp_path
) -> None:
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    monkeypatch.setenv("CAN_CHANNEL", "from-env")
    config = config_from_dict({}, "test", base_dir=tmp_path)
    assert (config.bus.interface, config.bus.channel, config.bus.origin) == (
        "virtual",
        "from-env",
        "python-can",
    )
    named = config_from_dict({"bus": {"interface": "virtual"}}, "test", base_dir=tmp_path)
    assert (named.bus.channel, named.bus.origin) == ("rollcan", "config")


def test_two_buses_outputs_go_to_the_output_bus(tmp_path) -> None:
    data = {
        "bus": {"interface": "virtual", "channel": "in-bus"},
        "output_bus": {"interface": "virtual", "channel": "out-bus"},
        "health_interval": 0.2,
    }
    config = config_from_dict(data, "test", base_dir=tmp_path)
    daemon = Daemon(config)
    with (
        can.Bus(interface="virtual", channel="in-bus") as inbus,
        can.Bus(interface="virtual", channel="out-bus") as outbus,
    ):
        thread = threading.Thread(target=daemon.run)
        thread.start()
        try:
            assert daemon.running.wait(5.0)
            time.sleep(0.3)
            on_out = [m for m in iter(lambda: outbus.recv(0.0), None)]
            on_in = [m for m in iter(lambda: inbus.recv(0.0), None)]
        finally:
            daemon.stop()
            thread.join(5.0)
    assert len(on_out) >= 10
    assert {m.arbitration_id for m in on_out} == {
        m.frame_id
        for m in load_database(config.output.dbc).messages
        if m.name.startswith("ROLLCAN_")
    } & {m.arbitration_id for m in on_out}
    assert on_in == []  # nothing was sent on the input bus


def test_j1939_outputs_go_out_on_the_configured_pgn_source_address_and_priority(
    tmp_path,
) -> None:
    output = {"source_address": 0x80, "priority": 6, "state_pgn": 0xFF10, "warning_pgn": 0xFF11}
    config = config_from_dict({"output": output}, "test", base_dir=tmp_path)
    frames = Gateway(config).step(0.0).frames
    assert [(f.is_extended_id, j1939_pgn(f.arbitration_id)) for f in frames] == [
        (True, 0xFF10),
        (True, 0xFF11),
    ]
    assert all(f.arbitration_id >> 26 == 6 and f.arbitration_id & 0xFF == 0x80 for f in frames)
    # The checksum is the project's, with the DBC message's data ID, as rollcan reads it.
    db = load_database(config.output.dbc)
    for f, name in zip(frames, ("ROLLCAN_STATE", "ROLLCAN_WARNING"), strict=True):
        data_id = db.get_message_by_name(name).frame_id & 0xFF
        assert f.data[0] == Crc8SaeJ1850.calc(bytes(f.data[1:]) + bytes([data_id]))


def test_check_config_prints_every_bus_key(tmp_path, capsys) -> None:
    (tmp_path / "car.dbc").write_text(DBC)
    layout = LAYOUTS["toyota"]
    lines = ['dbc = "car.dbc"', "[bus]", 'interface = "virtual"', "fd = true"]
    lines += ["[output_bus]", 'interface = "virtual"', 'channel = "out"', "[output]"]
    keys = {**output_keys(layout, maker_dbc(layout, tmp_path)), "source_address": 0x80,
            "priority": 6, "state_pgn": 0xFF10, "warning_pgn": 0xFF11}  # fmt: skip
    lines += [f"{k} = {v!r}".replace("'", '"') for k, v in keys.items()]
    for section, tables in MAPPING.items():
        for name, table in tables.items():
            lines.append(f"[{section}.{name}]")
            lines += [f"{k} = {v!r}".replace("'", '"') for k, v in table.items()]
    lines += ["range_check = false"]  # on the last input (wheel_fr)
    path = tmp_path / "car.toml"
    path.write_text("\n".join(lines) + "\n")
    assert main(["check-config", str(path)]) == 0
    out = capsys.readouterr().out
    for expected in (
        "fd=True",
        "out bus  interface=virtual channel=out",
        "as J1939 source_address=128 priority=6 state_pgn=65296 warning_pgn=65297",
        "crc=CHECKSUM:toyota:data_id=none counter=COUNTER",
        "IMU_MUX.RollRate scale=0.0174532925 offset=0 period=10 ms timeout=50 ms mux=0 "
        "counter=Counter:max_delta=1 crc=Crc:crc8_sae_j1850:data_id=none",
        "VDC2.YawRate scale=1 offset=0 period=10 ms timeout=50 ms j1939 source_address=11",
        "WHEELS_FD.FR scale=0.277777778 offset=0 period=10 ms timeout=50 ms "
        "counter=Counter:max_delta=1 crc=Crc16:autosar_p05:data_id=4660 range_check=false",
    ):
        assert expected in out, expected
