"""Helpers that drive the real pieces: `ip`, can-utils (candump, cansend) and python-can."""

from __future__ import annotations

import subprocess
import time
from pathlib import Path
from types import TracebackType

import can

CHANNEL = "vcan0"
MARKER_ID = 0x7FF
"""An ID no test and no DBC message uses: sent until a recorder shows it is listening."""


def ip_link(*args: str) -> None:
    """Run `ip link ARGS`; raise with ip's message if it fails."""
    done = subprocess.run(["ip", "link", *args], capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"ip link {' '.join(args)}: {done.stderr.strip()}")


def ensure_link_up(channel: str = CHANNEL) -> None:
    """Create `channel` as a vcan interface if it is missing, and set it up."""
    shown = subprocess.run(["ip", "link", "show", channel], capture_output=True, text=True)
    if shown.returncode != 0:
        ip_link("add", "dev", channel, "type", "vcan")
    ip_link("set", channel, "up")


def link_is_up(channel: str = CHANNEL) -> bool:
    """True if `ip link show` reports `channel` UP."""
    shown = subprocess.run(["ip", "-o", "link", "show", channel], capture_output=True, text=True)
    flags = shown.stdout.split("<", 1)[-1].split(">", 1)[0].split(",")
    return shown.returncode == 0 and "UP" in flags


def set_mtu(mtu: int, channel: str = CHANNEL) -> None:
    """Set `channel`'s MTU (72: CAN FD, 16: classical); vcan takes it only while down."""
    ip_link("set", channel, "down")
    ip_link("set", channel, "mtu", str(mtu))
    ip_link("set", channel, "up")


def cansend(frame: str, channel: str = CHANNEL) -> None:
    """Send one frame with can-utils' cansend, e.g. "123#DEADBEEF" or "00000123#01"."""
    subprocess.run(["cansend", channel, frame], check=True, capture_output=True, text=True)


def cansend_text(msg: can.Message) -> str:
    """`msg` in cansend's syntax: ID#DATA, 8 hex digits for a 29-bit ID, ID##FLAGS DATA
    for CAN FD (flags: 1 = bit-rate switch)."""
    can_id = f"{msg.arbitration_id:08X}" if msg.is_extended_id else f"{msg.arbitration_id:03X}"
    if msg.is_fd:
        return f"{can_id}##{int(msg.bitrate_switch):X}{bytes(msg.data).hex().upper()}"
    return f"{can_id}#{bytes(msg.data).hex().upper()}"


def open_bus(channel: str = CHANNEL, **kwargs) -> can.BusABC:
    """A python-can SocketCAN bus on `channel` (receives its own frames: off)."""
    return can.Bus(interface="socketcan", channel=channel, **kwargs)


class Candump:
    """`candump -L` recording vcan0 into a file, started and proven to be listening.

    candump runs with -D so that it survives the link going down. On entry a marker frame
    (ID 0x7FF) is sent until it shows up in the file: from then on nothing is missed.
    """

    def __init__(self, path: Path, channel: str = CHANNEL, timeout: float = 30.0) -> None:
        self.path = path
        self.channel = channel
        self.timeout = timeout
        self._process: subprocess.Popen | None = None

    def __enter__(self) -> Candump:
        self._file = self.path.open("w")
        self._process = subprocess.Popen(
            ["candump", "-L", "-D", self.channel],
            stdout=self._file,
            stderr=subprocess.PIPE,
            text=True,
        )
        with open_bus(self.channel) as bus:
            deadline = time.monotonic() + self.timeout
            while f"{MARKER_ID:03X}#" not in self.path.read_text():
                if self._process.poll() is not None:
                    raise RuntimeError(f"candump exited: {self._process.stderr.read()}")
                if time.monotonic() > deadline:
                    raise TimeoutError(f"candump recorded no marker within {self.timeout} s")
                bus.send(can.Message(arbitration_id=MARKER_ID, data=b"mark", is_extended_id=False))
                time.sleep(0.2)
        return self

    def stop(self) -> None:
        """Stop candump (SIGTERM) and close the file; idempotent."""
        if self._process is not None and self._process.poll() is None:
            self._process.terminate()
            self._process.wait(timeout=10)
        if not self._file.closed:
            self._file.close()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()

    def frames(self) -> list[can.Message]:
        """The recorded frames (marker frames left out), read with python-can's reader."""
        if not self._file.closed:
            self._file.flush()
        return [
            msg
            for msg in can.CanutilsLogReader(self.path)
            if msg.is_extended_id or msg.arbitration_id != MARKER_ID
        ]
