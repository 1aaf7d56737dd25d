"""Config loading: defaults that work, errors that name the file, the key and the range."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from rollcan.cli import main
from rollcan.gateway.config import (
    INPUT_FLAGS,
    config_from_dict,
    default_config,
    describe,
    load_config,
    project_dbc_path,
    with_bus,
)
from rollcan.vehicle import ConfigError

EXAMPLE = Path(__file__).parents[2] / "examples" / "foreign_car"


def test_defaults_run_on_udp_multicast_on_this_host_with_the_project_dbc() -> None:
    config = default_config()
    assert (config.bus.interface, config.bus.channel) == ("udp_multicast", "239.74.163.2")
    assert config.bus.kwargs == {}  # hop_limit 0 is added when the bus opens (bus_kwargs)
    assert config.bus.interface_kwargs() == {"hop_limit": 0}
    assert "kwargs={'hop_limit': 0}" in describe(config)  # check-config says so
    named = config_from_dict({"bus": {"kwargs": {"hop_limit": 1}}}, "t", Path.cwd())
    assert named.bus.interface_kwargs() == {"hop_limit": 1}  # a config may reach the LAN
    assert config.dbc == project_dbc_path() and config.dbc.resolve().name == "rollcan.dbc"
    assert config.rate_hz == 100.0
    assert {m.name for m in config.inputs} == set(INPUT_FLAGS)
    steer = next(m for m in config.inputs if m.name == "delta_f")
    assert steer.scale == pytest.approx(math.radians(1.0) / 16.0)
    assert (steer.period, steer.timeout) == (0.01, 0.05)  # GenMsgCycleTime 10 ms, 5 periods
    wheel = next(m for m in config.inputs if m.name == "wheel_fl")
    assert (wheel.period, wheel.scale) == (0.02, pytest.approx(1 / 3.6))
    assert with_bus(config, channel="239.1.2.3", interface=None).bus.interface == "udp_multicast"
    # a channel udp_multicast cannot open (one named for the virtual bus) is refused at start
    with pytest.raises(ConfigError, match=r"--channel = 'x': udp_multicast's channel is an IP"):
        with_bus(config, channel="x")
    with pytest.raises(ConfigError, match=r"bus\.channel = 'mybus': udp_multicast's channel"):
        config_from_dict({"bus": {"channel": "mybus"}}, "t", Path.cwd())
    assert with_bus(config, channel="ff11::1:7279").bus.channel == "ff11::1:7279"
    # A channel left at its interface's default follows a new interface; a named one stays.
    assert with_bus(config, interface="virtual").bus.channel == "rollcan"
    assert with_bus(config, interface="virtual", channel="x").bus.channel == "x"
    virtual = with_bus(config, interface="virtual", channel="239.9.9.9")
    assert with_bus(virtual, interface="udp_multicast").bus.channel == "239.9.9.9"


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "gw.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("rate_hz = 0.5", "rate_hz = 0.5: must be in [1, 1000]"),
        ("rate_hz = 'fast'", "rate_hz = 'fast': must be a number in [1, 1000]"),
        ("colour = 1", "unknown key(s) colour"),
        ("[bus]\nbitrate = -5", "bus.bitrate = -5: must be an integer"),
        ("[bus]\nspeed = 1", "unknown key(s) bus.speed"),
        ("dbc = 'nope.dbc'", "nope.dbc: no such file"),
        ("[vehicle]\nk_phi = -1", "k_phi = -1"),
        ("[estimator]\nbogus = 1", "bogus"),
        (
            "[inputs.ay_m]\nmessage = 'IMU_YAW_ACCEL'\nsignal = 'LatAcel'",
            "inputs.ay_m.signal = 'LatAcel': no such signal in IMU_YAW_ACCEL",
        ),
        ("[inputs.ay_m]\nmessage = 'IMU'\nsignal = 'x'", "inputs.ay_m.message = 'IMU': no such"),
        ("[inputs.lat]\nmessage = 'IMU_YAW_ACCEL'\nsignal = 'LatAccel'", "inputs.lat: unknown"),
        (
            "[inputs.ay_m]\nmessage = 'IMU_YAW_ACCEL'\nsignal = 'LatAccel'\nunit = 'furlong'",
            "inputs.ay_m.unit = 'furlong': must be one of",
        ),
        (
            "[inputs.ay_m]\nmessage = 'IMU_YAW_ACCEL'\nsignal = 'LatAccel'\ntimeout = 0.001",
            "inputs.ay_m.timeout = 0.001: must be in [0.01, 600]",
        ),
        (
            "[inputs.ay_m]\nmessage = 'IMU_YAW_ACCEL'\nsignal = 'LatAccel'\n"
            "crc_signal = 'LatAccel'",
            "inputs.ay_m.crc_signal = 'LatAccel': crc8_sae_j1850 needs an unsigned 8-bit field",
        ),
        (
            "[inputs.ay_m]\nmessage = 'IMU_YAW_ACCEL'\nsignal = 'LatAccel'\n"
            "crc_signal = 'IMU_YAW_ACCEL_CRC'\ncrc_algorithm = 'md5'",
            "inputs.ay_m.crc_algorithm = 'md5': must be one of autosar_p01, autosar_p01_alt",
        ),
        (
            "[inputs.ay_m]\nmessage = 'IMU_YAW_ACCEL'\nsignal = 'LatAccel'\n"
            "counter_signal = 'IMU_YAW_ACCEL_COUNTER'\n"
            "[inputs.ax_m]\nmessage = 'IMU_YAW_ACCEL'\nsignal = 'LongAccel'",
            "inputs.ay_m and inputs.ax_m read message IMU_YAW_ACCEL with different",
        ),
    ],
)
def test_errors_name_file_key_and_range(tmp_path, text, expected) -> None:
    path = _write(tmp_path, text)
    with pytest.raises(ConfigError) as info:
        load_config(path)
    assert str(path) in str(info.value)
    assert expected in str(info.value)


def test_foreign_dbc_needs_a_mapping(tmp_path) -> None:
    path = _write(tmp_path, f"dbc = '{EXAMPLE / 'foreign.dbc'}'")
    with pytest.raises(ConfigError, match="inputs: required when dbc is not the project DBC"):
        load_config(path)


def test_vehicle_from_a_file_and_partial_mapping(tmp_path) -> None:
    (tmp_path / "van.toml").write_text("[vehicle]\nname = 'van'\nsteering_ratio = 20.0\n")
    path = _write(
        tmp_path,
        "vehicle = 'van.toml'\n"
        "[inputs.delta_f]\nmessage = 'STEERING'\nsignal = 'SteeringWheelAngle'\n"
        "unit = 'deg'\nper_steering_ratio = true\nperiod = 0.02\n",
    )
    config = load_config(path)
    assert config.vehicle.steering_ratio == 20.0
    (steer,) = config.inputs
    assert steer.scale == pytest.approx(math.radians(1.0) / 20.0)
    assert (steer.period, steer.timeout) == (0.02, pytest.approx(0.1))


def test_check_config_prints_the_resolved_mapping(capsys) -> None:
    assert main(["check-config", str(EXAMPLE / "rollcan.toml")]) == 0
    out = capsys.readouterr().out
    assert "SAS_Status.SAS_Angle scale=-0.000997331" in out  # -pi/180 / 17.5
    assert "crc=SAS_CRC:crc8_autosar:data_id=42" in out
    assert "ay_m      IMU_Motion.IMU_AccelLat scale=9.81" in out


def test_check_config_reports_errors(tmp_path, capsys) -> None:
    path = _write(tmp_path, "rate_hz = 5000")
    assert main(["check-config", str(path)]) == 2
    assert "rate_hz = 5000: must be in [1, 1000]" in capsys.readouterr().err
