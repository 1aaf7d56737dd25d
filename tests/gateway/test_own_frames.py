"""An output message whose ID is a mapped input's, sent on the bus the inputs are read
from, is refused (check-config, the daemon at start, a --channel that moves [bus] onto
[output_bus]): the gateway would decode its own frames as its inputs."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from rollcan.cli import main
from rollcan.gateway.config import config_from_dict, load_config, with_bus
from rollcan.resources import project_dbc_path
from rollcan.vehicle import ConfigError
from tests.gateway.features_car import DBC, MAPPING

ROOT = Path(__file__).parents[2]


def _output_dbc(folder: Path, state_id: int, message: str = "ROLLCAN_STATE") -> Path:
    """The project DBC's output messages alone, `message` (ROLLCAN_STATE's ID 928,
    ROLLCAN_ROAD's 930) at `state_id`."""
    text = project_dbc_path().read_text()
    head = text[: text.index("BO_ ")]
    body = text[text.index("BO_ 928 ROLLCAN_STATE") : text.index("\n\n\nCM_")]
    old = {"ROLLCAN_STATE": 928, "ROLLCAN_ROAD": 930}[message]
    assert f"BO_ {old} {message}:" in body
    path = folder / "out.dbc"
    path.write_text(head + body.replace(f"BO_ {old} ", f"BO_ {state_id} ") + "\n")
    return path


def _config(folder: Path, state_id: int, *extra: str, message: str = "ROLLCAN_STATE") -> Path:
    _output_dbc(folder, state_id, message)
    path = folder / "gw.toml"
    lines = ["[bus]", 'interface = "virtual"', 'channel = "car"', *extra]
    path.write_text("\n".join([*lines, "[output]", 'dbc = "out.dbc"']) + "\n")
    return path


SAME_BUS = [
    pytest.param((), "no [output_bus]: the outputs go on [bus]", id="no-output-bus"),
    pytest.param(
        ("[output_bus]", 'interface = "virtual"', 'channel = "car"'),
        "[output_bus] is [bus] (virtual channel car)",
        id="output-bus-on-the-input-bus",
    ),
]


@pytest.mark.parametrize(("extra", "where"), SAME_BUS)
def test_check_config_refuses_an_output_id_that_is_a_mapped_input(
    tmp_path, capsys, extra, where
) -> None:
    path = _config(tmp_path, 304, *extra)  # 0x130: IMU_YAW_ACCEL, the yaw rate and a_y
    assert main(["check-config", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert str(path) in err
    assert "output.state_message = 'ROLLCAN_STATE' (ID 0x130) collides with inputs." in err
    assert "message = 'IMU_YAW_ACCEL' (ID 0x130)" in err
    assert where in err
    assert "would decode its own frames as input" in err


def test_the_road_frame_is_checked_as_the_others(tmp_path, capsys) -> None:
    """ROLLCAN_ROAD goes out where the output DBC has it: its ID is rollcan's too."""
    assert main(["check-config", str(_config(tmp_path, 194, message="ROLLCAN_ROAD"))]) == 2
    err = capsys.readouterr().err
    assert "output.dbc's ROLLCAN_ROAD (ID 0xC2) collides with inputs.delta_f.message" in err
    assert "'STEERING' (ID 0xC2)" in err


def test_an_output_bus_of_its_own_takes_any_id(tmp_path, capsys) -> None:
    extra = ("[output_bus]", 'interface = "virtual"', 'channel = "rollcan-out"')
    assert main(["check-config", str(_config(tmp_path, 304, *extra))]) == 0
    assert "ROLLCAN_STATE" in capsys.readouterr().out


def test_an_id_no_input_reads_is_taken(tmp_path) -> None:
    assert load_config(_config(tmp_path, 0x3A5)).output.dbc == tmp_path / "out.dbc"


def test_the_daemon_refuses_it_at_start(tmp_path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "rollcan", "run", "--config", str(_config(tmp_path, 416))],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2, proc.stderr
    assert "(ID 0x1A0) collides with inputs.wheel_" in proc.stderr
    assert "'WHEEL_SPEEDS' (ID 0x1A0)" in proc.stderr
    assert "Traceback" not in proc.stderr and "rollcan running" not in proc.stderr


def test_a_command_line_channel_that_moves_bus_onto_output_bus_is_refused(tmp_path) -> None:
    extra = ("[output_bus]", 'interface = "virtual"', 'channel = "rollcan-out"')
    config = load_config(_config(tmp_path, 304, *extra))
    assert with_bus(config, channel="other").bus.channel == "other"
    with pytest.raises(ConfigError, match=r"collides with inputs\..*'IMU_YAW_ACCEL' \(ID 0x130\)"):
        with_bus(config, channel="rollcan-out")


@pytest.mark.parametrize(("source_address", "refused"), [(0x0B, True), (0x2A, False)])
def test_a_j1939_output_is_matched_as_the_inputs_are(tmp_path, source_address, refused) -> None:
    """VDC2 is read by PGN 0xFEC9 from source address 0x0B, any priority: an output on
    that PGN from 0x0B would be read as the yaw rate; from another address it is not."""
    (tmp_path / "car.dbc").write_text(DBC)
    output = {"state_pgn": 0xFEC9, "source_address": source_address, "priority": 3}
    data = {"dbc": "car.dbc", **MAPPING, "output": output}
    if not refused:
        assert config_from_dict(data, "test", base_dir=tmp_path).output.j1939
        return
    with pytest.raises(ConfigError) as info:
        config_from_dict(data, "test", base_dir=tmp_path)
    assert "output.state_message = 'ROLLCAN_STATE' (ID 0xCFEC90B) collides with" in str(info.value)
    assert "message = 'VDC2' (ID 0x18FEC90B, read as J1939 PGN 0xFEC9 from 11)" in str(info.value)
