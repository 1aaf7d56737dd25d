"""Fixtures for the SocketCAN suite: real vcan0, real can-utils, real python-can.

These tests need a kernel with CAN (vcan, can-raw) and a `vcan0` interface. The CI and
development machines have none: `scripts/socketcan-vm-test` runs this folder inside a VM
that has them. Elsewhere every test here is skipped with the reason; inside the VM
(ROLLCAN_VM=1, set by scripts/vm/guest) a missing piece fails instead of skipping.
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.vm.canbus import CHANNEL, ensure_link_up


def _socketcan_missing() -> str | None:
    """Why this machine cannot run the SocketCAN suite, or None if it can."""
    if not hasattr(socket, "AF_CAN"):
        return "this Python has no socket.AF_CAN"
    try:
        socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
    except OSError as exc:
        return f"this kernel has no SocketCAN (socket(AF_CAN): {exc})"
    for tool in ("ip", "candump", "cansend", "canplayer"):
        if shutil.which(tool) is None:
            return f"{tool} not found (Debian packages iproute2, can-utils)"
    shown = subprocess.run(["ip", "link", "show", CHANNEL], capture_output=True, text=True)
    if shown.returncode != 0:
        return f"no {CHANNEL} interface ({shown.stderr.strip()})"
    return None


@pytest.fixture(autouse=True, scope="session")
def _require_socketcan() -> None:
    reason = _socketcan_missing()
    if reason is None:
        return
    if os.environ.get("ROLLCAN_VM"):
        pytest.fail(f"inside the VM but SocketCAN is unusable: {reason}", pytrace=False)
    pytest.skip(f"{reason}: run scripts/socketcan-vm-test for these tests")


@pytest.fixture(autouse=True)
def _vcan0_up() -> Iterator[None]:
    """Each test starts and leaves with vcan0 present and up (some take it down)."""
    ensure_link_up()
    yield
    ensure_link_up()


@pytest.fixture
def artefacts(tmp_path: Path) -> Path:
    """A folder for this test's recordings (scripts/vm/guest copies them to .vm/out).

    Local, not on the shared folder: every write there is a round trip to the host,
    which the emulated guest cannot afford for candump's one write per frame.
    """
    return tmp_path
