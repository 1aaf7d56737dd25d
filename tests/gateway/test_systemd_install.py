"""`rollcan systemd-install --root DIR`: the shipped files, written where systemd reads them."""

from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

from rollcan.cli import main
from rollcan.gateway.config import load_config
from rollcan.gateway.systemd_files import UNIT_EXEC, install

UNIT = "etc/systemd/system/rollcan.service"
CONFIG = "etc/rollcan/rollcan.toml"


def _exec_start(unit: Path) -> str:
    return next(line for line in unit.read_text().splitlines() if line.startswith("ExecStart="))


def test_install_writes_unit_network_and_config_under_the_root(tmp_path, capsys) -> None:
    assert main(["systemd-install", "--root", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    for relative in (UNIT, "etc/systemd/network/80-can0.network", CONFIG):
        assert (tmp_path / relative).is_file(), out
        assert f"wrote {tmp_path / relative}" in out
        assert (tmp_path / relative).stat().st_mode & 0o777 == 0o644
    assert not (tmp_path / "etc/systemd/network/80-vcan0.netdev").exists()
    # ExecStart runs the rollcan that did the install, not the shipped /opt path.
    exec_start = _exec_start(tmp_path / UNIT)
    assert UNIT_EXEC not in exec_start
    assert exec_start.startswith(f"ExecStart={Path(sys.executable).with_name('rollcan')} run ")
    config = load_config(tmp_path / CONFIG)
    assert (config.bus.interface, config.bus.channel) == ("socketcan", "can0")


def test_vcan_bench_gets_the_vcan_netdev_and_channel(tmp_path) -> None:
    done = install(tmp_path, vcan=True, command="/usr/bin/rollcan")
    written = {w.path.relative_to(tmp_path).as_posix() for w in done if w.action == "wrote"}
    assert written == {
        UNIT,
        "etc/systemd/network/80-vcan0.netdev",
        "etc/systemd/network/80-vcan0.network",
        CONFIG,
    }
    assert load_config(tmp_path / CONFIG).bus.channel == "vcan0"
    assert _exec_start(tmp_path / UNIT).startswith("ExecStart=/usr/bin/rollcan run --config")


def test_a_second_install_keeps_the_users_config_and_replaces_the_unit(tmp_path) -> None:
    install(tmp_path, command="/usr/bin/rollcan")
    config = tmp_path / CONFIG
    edited = config.read_text().replace("rate_hz = 100.0", "rate_hz = 50.0")
    config.write_text(edited)
    again = {w.path.relative_to(tmp_path).as_posix(): w.action for w in install(tmp_path)}
    assert again[CONFIG] == "kept" and config.read_text() == edited
    assert again["etc/systemd/network/80-can0.network"] == "same"
    assert again[UNIT] == "wrote"  # another command: the unit follows the new rollcan
    forced = {
        w.path.relative_to(tmp_path).as_posix(): w.action for w in install(tmp_path, force=True)
    }
    assert forced[CONFIG] == "wrote" and "rate_hz = 100.0" in config.read_text()


def test_report_warns_when_protecthome_would_hide_rollcan(tmp_path, capsys) -> None:
    from rollcan.gateway.systemd_files import report

    done = install(tmp_path, command="/home/me/rollcan/.venv/bin/rollcan")
    text = report(done, tmp_path, "/home/me/rollcan/.venv/bin/rollcan")
    assert "ProtectHome=yes hides /home" in text


def test_report_warns_when_privatetmp_would_hide_rollcan(tmp_path, monkeypatch) -> None:
    """A clone in /tmp, /var/tmp or the temporary folder (tempfile.gettempdir()): the
    unit's PrivateTmp=yes gives the service an empty one; said, as for /home."""
    from rollcan.gateway.systemd_files import report

    scratch = Path("/srv/no-such-scratch")  # outside /tmp: only gettempdir() names it
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))  # as TMPDIR=scratch would
    done = install(tmp_path / "root", command="/opt/rollcan/venv/bin/rollcan")
    elsewhere = Path("/opt/rollcan/venv/lib/rollcan")
    for command, package in (
        ("/tmp/rollcan/.venv/bin/rollcan", elsewhere),
        ("'/var/tmp/my clone/.venv/bin/python' -m rollcan", elsewhere),
        (f"{scratch}/clone/.venv/bin/rollcan", elsewhere),
        ("/opt/rollcan/venv/bin/rollcan", scratch / "clone" / "rollcan"),  # pip install -e
    ):
        text = report(done, tmp_path / "root", command, package)
        (warning,) = [line for line in text.splitlines() if line.startswith("warning:")]
        assert "PrivateTmp=yes" in warning, (command, text)
    text = report(done, tmp_path / "root", "/opt/rollcan/venv/bin/rollcan", elsewhere)
    assert "warning" not in text


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze not found")
def test_installed_unit_verifies_clean(tmp_path) -> None:
    exe = Path(sys.executable).with_name("rollcan")
    if not exe.exists():
        pytest.skip(f"{exe} not installed (scripts/install puts it there)")
    install(tmp_path, command=str(exe))
    proc = subprocess.run(
        ["systemd-analyze", "verify", str(tmp_path / UNIT)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "" and proc.stderr.strip() == "", proc.stderr
