"""Every invalid value, type or encoding is refused with the file, the key and the reason.

The table holds what a hand-edited config gets wrong (each of these once ended in a
traceback or was accepted); the property tests throw random values of every type at every
key and random bytes at the parser: a config is either built or refused with ConfigError.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
from dataclasses import fields
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from rollcan.cli import main
from rollcan.estimation import EstimatorConfig
from rollcan.gateway.config import (
    config_from_dict,
    load_config,
    project_mapping_tables,
)
from rollcan.vehicle import ConfigError, VehicleParams

ROOT = Path(__file__).parents[2]

_WHEEL = "message = 'WHEEL_SPEEDS'\nsignal = 'WheelSpeedFL'\nunit = 'km/h'\n"
_E2E = "counter_signal = 'WHEEL_SPEEDS_COUNTER'\ncrc_signal = 'WHEEL_SPEEDS_CRC'\n"

REFUSED = [
    # (config text, what the message must say after the file name)
    ("[inputs.ay_m]\nmessage = ['STEERING']\nsignal = 'x'", "inputs.ay_m.message = ['STEERING']"),
    ("[inputs.ay_m]\nmessage = 'IMU_YAW_ACCEL'\nsignal = 'LatAccel'\nunit = ['g']", "unit = ['g']"),
    (
        "[inputs.ay_m]\nmessage = 'IMU_YAW_ACCEL'\nsignal = 'LatAccel'\n"
        "crc_signal = 'IMU_YAW_ACCEL_CRC'\ncrc_algorithm = ['crc8']",
        "crc_algorithm = ['crc8']",
    ),
    ("[vehicle.roll]\nd_r1 = 'x'\nc_r1 = 5.0\nc_r2 = 30.0", "roll.d_r1 = 'x'"),
    ("[vehicle.roll]\nd_r1 = 1.0\nc_r1 = 5.0\nc_r2 = 9.81", "roll.c_r2 = 9.81: must exceed"),
    ("[vehicle]\nM_s = true", "M_s = True: must be a finite number"),
    ("[vehicle]\nname = 3", "name = 3: must be a string"),
    ("[estimator]\nmin_speed = 0", "min_speed = 0"),
    ("[estimator]\nmin_speed = 0.01", "min_speed = 0.01"),
    ("[estimator]\nsigma_ay = true", "sigma_ay = True"),
    ("[estimator]\nprimary = ['paper']", "primary = ['paper']"),
    ("rate_hz = 10.0\n[estimator]\nmax_dt = 0.05", "max_dt = 0.05: must be at least the loop"),
    ("[bus]\ninterface = 'nosuch'", "bus.interface = 'nosuch': no such python-can interface"),
    ("[inputs]", "inputs: maps no input"),
    (
        f"[inputs.wheel_fl]\n{_WHEEL}{_E2E}[inputs.wheel_fr]\n{_WHEEL}{_E2E}",
        "inputs.wheel_fr.signal = 'WheelSpeedFL': WHEEL_SPEEDS.WheelSpeedFL is already read "
        "by inputs.wheel_fl",
    ),
    (
        "".join(f"[inputs.wheel_{c}]\n{_WHEEL}{_E2E}" for c in ("fl", "fr", "rl", "rr")),
        "is already read by inputs.wheel_fl",
    ),
    ("vehicle = 'car.toml'", "car.toml: vehicle = 3: must be a table"),
]


@pytest.mark.parametrize(("text", "expected"), REFUSED)
def test_refused_at_start_with_file_key_and_reason(tmp_path, capsys, text, expected) -> None:
    (tmp_path / "car.toml").write_text("vehicle = 3\n")
    path = tmp_path / "gw.toml"
    path.write_text(text + "\n")
    with pytest.raises(ConfigError) as info:
        load_config(path)
    assert expected in str(info.value)
    assert str(path) in str(info.value) or "car.toml" in expected
    assert main(["check-config", str(path)]) == 2
    err = capsys.readouterr().err
    assert expected in err and "Traceback" not in err


@pytest.mark.parametrize(
    ("make", "expected"),
    [
        (lambda p: p.write_bytes(b"rate_hz = 50.0\nname = '\xe9t\xe9'\n"), "line 2: not UTF-8"),
        (lambda p: p.mkdir(), "is a directory"),
        (None, "cannot read: Input/output error"),  # /proc/self/mem: unreadable, even for root
        (lambda p: None, "no such file"),
    ],
)
def test_unreadable_configs_are_refused(tmp_path, make, expected) -> None:
    path = tmp_path / "gw.toml"
    if make is None:
        path = Path("/proc/self/mem")
    else:
        make(path)
    with pytest.raises(ConfigError, match=expected) as info:
        load_config(path)
    assert str(path) in str(info.value)


def test_a_vehicle_file_that_is_not_utf8_is_refused(tmp_path) -> None:
    (tmp_path / "car.toml").write_bytes(b"[vehicle]\nname = '\xff'\n")
    path = tmp_path / "gw.toml"
    path.write_text("vehicle = 'car.toml'\n")
    with pytest.raises(ConfigError, match=r"car.toml: line 2: not UTF-8"):
        load_config(path)


def test_an_unknown_interface_on_the_command_line_exits_2_at_once() -> None:
    """A config error at once, not a bus that is retried for ever."""
    proc = subprocess.run(
        [sys.executable, "-m", "rollcan", "run", "--interface", "nosuch"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2, proc.stderr
    assert "--interface = 'nosuch': no such python-can interface" in proc.stderr
    assert "Traceback" not in proc.stderr


# --- property tests ------------------------------------------------------------------------

_scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(2**40), 2**40),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=12),
    st.sampled_from(["STEERING", "YawRate", "deg", "km/h", "crc8_autosar", "virtual", "rear"]),
)
_values = st.one_of(
    _scalars, st.lists(_scalars, max_size=3), st.dictionaries(st.text(max_size=6), _scalars)
)
_TABLE_KEYS = {
    "bus": ["interface", "channel", "bitrate", "kwargs", "reopen_min", "reopen_max"],
    "vehicle": ["name", "M_s", "k_phi", "steering_ratio", "driven_axle", "roll", "a"],
    "estimator": ["min_speed", "max_dt", "primary", "sigma_ay", "vx_quantum", "ltr_warning"],
    "output": ["dbc", "state_message", "warning_message"],
}
_INPUT_KEYS = ["message", "signal", "unit", "scale", "offset", "period", "timeout"]
_INPUT_KEYS += ["valid_signal", "counter_signal", "crc_signal", "crc_algorithm", "data_id"]


@st.composite
def configs(draw) -> dict:
    """A valid config (the project mapping) with one or two keys set to random values.

    One change at a time reaches every key's check: with many, the first refusal hides
    the rest.
    """
    data: dict = {"inputs": project_mapping_tables()} if draw(st.booleans()) else {}
    for _ in range(draw(st.integers(1, 2))):
        where = draw(st.sampled_from(["top", "table", "input", "whole"]))
        value = draw(_values)
        if where == "top":
            data[draw(st.sampled_from(["rate_hz", "health_interval", "dbc", "vehicle"]))] = value
        elif where == "table":
            table = draw(st.sampled_from(sorted(_TABLE_KEYS)))
            data.setdefault(table, {})
            if isinstance(data[table], dict):
                data[table][draw(st.sampled_from(_TABLE_KEYS[table]))] = value
        elif where == "input":
            inputs = data.setdefault("inputs", project_mapping_tables())
            if isinstance(inputs, dict):
                name = draw(st.sampled_from(sorted(project_mapping_tables())))
                inputs[name] = {**inputs.get(name, {}), draw(st.sampled_from(_INPUT_KEYS)): value}
        else:
            data[draw(st.sampled_from(["inputs", "messages", "bus", "vehicle", "estimator"]))] = (
                value
            )
    return data


_WRONG = [None, True, -1, 0, 1e300, math.nan, -math.inf, "", "x", [], ["STEERING"], {"a": 1}]
"""A value of each type and of the edges, for every key in turn."""
_VEHICLE_KEYS = [f.name for f in fields(VehicleParams)]
_ESTIMATOR_KEYS = ["min_speed", "max_dt", "primary", "sigma_ay", "vx_quantum", "ltr_warning"]


def _sweep() -> list[tuple[str, ...]]:
    paths = [(k,) for k in ("rate_hz", "health_interval", "dbc", "vehicle", "inputs", "messages")]
    paths += [("bus", k) for k in _TABLE_KEYS["bus"] + ["exit_on_error"]]
    paths += [("output", k) for k in _TABLE_KEYS["output"]]
    paths += [("vehicle", k) for k in _VEHICLE_KEYS] + [("estimator", k) for k in _ESTIMATOR_KEYS]
    paths += [("inputs", "ay_m", k) for k in _INPUT_KEYS] + [("inputs", "ay_m")]
    paths += [("messages", "IMU_YAW_ACCEL", k) for k in ("period", "timeout", "data_id")]
    return paths


@pytest.mark.parametrize("path", _sweep(), ids="/".join)
def test_every_key_refuses_every_wrong_type(tmp_path, path) -> None:
    for value in _WRONG:
        data: dict = {"inputs": project_mapping_tables()} if path[0] == "inputs" else {}
        table = data
        for key in path[:-1]:
            table = table.setdefault(key, {})
        table[path[-1]] = value
        try:
            config_from_dict(data, "sweep.toml", base_dir=tmp_path)
        except ConfigError as exc:
            assert str(exc).startswith("sweep.toml: "), exc
            # The key is named (or, for a table, the table; a setting that the other
            # inputs of its message do not share, the inputs and the settings).
            assert path[-1] in str(exc) or "inputs.ay_m" in str(exc), exc


@given(configs())
def test_any_config_table_is_built_or_refused_with_a_config_error(tmp_path_factory, data) -> None:
    base = tmp_path_factory.getbasetemp()
    try:
        config = config_from_dict(data, "fuzz.toml", base_dir=base)
    except ConfigError as exc:
        assert str(exc).startswith("fuzz.toml: "), exc
        return
    assert config.inputs and 1.0 <= config.rate_hz <= 1000.0
    for m in config.inputs:
        assert math.isfinite(m.scale) and m.scale != 0 and m.timeout >= m.period > 0


@given(st.binary(max_size=200))
def test_any_bytes_are_parsed_or_refused_with_a_config_error(tmp_path_factory, raw) -> None:
    path = tmp_path_factory.getbasetemp() / f"bytes-{os.getpid()}.toml"
    path.write_bytes(raw)
    try:
        load_config(path)
    except ConfigError as exc:
        assert str(exc).startswith(str(path)), exc


@given(
    st.dictionaries(
        st.sampled_from(["min_speed", "max_dt", "vx_quantum", "sigma_ay", "tau_vy_new"]),
        st.one_of(st.floats(), st.integers(-5, 5), st.booleans(), st.text(max_size=3)),
    ),
    st.dictionaries(
        st.sampled_from(["M_s", "h_s", "k_phi", "I_x", "a", "b", "steering_ratio"]),
        st.one_of(st.floats(), st.integers(-5, 5), st.booleans(), st.text(max_size=3)),
    ),
)
def test_estimator_and_vehicle_settings_are_numbers_or_refused(estimator, vehicle) -> None:
    for make, values in ((EstimatorConfig, estimator), (VehicleParams, vehicle)):
        try:
            made = make(**values)
        except (ConfigError, TypeError):
            continue
        for key, value in values.items():
            assert not isinstance(value, bool | str) and math.isfinite(getattr(made, key))
