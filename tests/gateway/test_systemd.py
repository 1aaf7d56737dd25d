"""The systemd files: the unit verifies, the example config loads, networkd files parse."""

from __future__ import annotations

import configparser
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from rollcan.gateway.config import load_config

SYSTEMD = Path(__file__).parents[2] / "systemd"
INSTALLED_EXEC = "/opt/rollcan/venv/bin/rollcan"


def _unit_here(tmp_path: Path) -> Path:
    """The unit with ExecStart pointing at this checkout's rollcan (verify needs it to exist)."""
    exe = Path(sys.executable).with_name("rollcan")
    if not exe.exists():
        pytest.skip(f"{exe} not installed (scripts/install puts it there)")
    unit = tmp_path / "rollcan.service"
    unit.write_text((SYSTEMD / "rollcan.service").read_text().replace(INSTALLED_EXEC, str(exe)))
    return unit


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze not found")
def test_systemd_analyze_verify_is_clean(tmp_path) -> None:
    unit = _unit_here(tmp_path)
    proc = subprocess.run(
        ["systemd-analyze", "verify", str(unit)], capture_output=True, text=True, timeout=60
    )
    # verify exits 0 even for unknown keys; it only prints them. Clean = no output at all.
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "" and proc.stderr.strip() == "", proc.stderr


def test_unit_has_the_service_contract() -> None:
    unit = configparser.ConfigParser(strict=False, interpolation=None)
    unit.optionxform = str
    unit.read(SYSTEMD / "rollcan.service")
    service = unit["Service"]
    assert service["Type"] == "notify"
    assert service["WatchdogSec"] and service["Restart"] == "on-failure"
    assert service["DynamicUser"] == "yes" and service["NoNewPrivileges"] == "yes"
    assert service["ProtectSystem"] == "strict"
    assert set(service["RestrictAddressFamilies"].split()) == {"AF_CAN", "AF_UNIX"}
    assert service["ExecStart"].startswith(INSTALLED_EXEC + " run --config /etc/rollcan/")


def test_example_etc_config_loads() -> None:
    config = load_config(SYSTEMD / "rollcan.toml")
    assert (config.bus.interface, config.bus.channel) == ("socketcan", "can0")
    assert len(config.inputs) == 9 and config.rate_hz == 100.0


@pytest.mark.parametrize(
    ("name", "section", "key", "value"),
    [
        ("80-can0.network", "CAN", "RestartSec", "100ms"),
        ("80-can0.network", "CAN", "BitRate", "500000"),
        ("80-vcan0.netdev", "NetDev", "Kind", "vcan"),
        ("80-vcan0.network", "Match", "Name", "vcan0"),
    ],
)
def test_networkd_files(name, section, key, value) -> None:
    parser = configparser.ConfigParser(interpolation=None)
    parser.optionxform = str
    parser.read(SYSTEMD / name)
    assert parser[section][key] == value
