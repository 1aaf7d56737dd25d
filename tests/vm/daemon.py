"""`rollcan run` as a child process on vcan0, and its stats file as numbers."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import can

from rollcan.gateway.stats import read_stats
from tests.vm.canbus import CHANNEL, open_bus

STATE_ID, WARNING_ID, ROAD_ID = 0x3A0, 0x3A1, 0x3A2
OUTPUT_IDS = (STATE_ID, WARNING_ID, ROAD_ID)
"""rollcan's frames on the project DBC: ROLLCAN_STATE, ROLLCAN_WARNING, ROLLCAN_ROAD."""


@dataclass(frozen=True)
class Health:
    """One write of the daemon's stats file (rollcan.gateway.stats): rates per s, totals."""

    writes: int
    rx: float
    tx: float
    steps: float
    decoded: int
    ignored: int
    error_frames: int
    rejected: Counter[str]
    overruns: int
    send_errors: int
    send_skipped: int
    bus_errors: int
    reopens: int
    output_bus_received: int
    decoded_by_message: Counter[str]

    @classmethod
    def from_stats(cls, stats: dict) -> Health:
        """The figures this suite reads, from a parsed stats file."""
        c, rates = stats["counts"], stats["rates"]
        return cls(
            writes=stats["writes"],
            rx=rates["rx"],
            tx=rates["tx"],
            steps=rates["steps"],
            decoded=c["decoded"],
            ignored=c["ignored"],
            error_frames=c["error_frames"],
            rejected=Counter(c["rejected"]),
            overruns=c["overruns"],
            send_errors=c["send_errors"],
            send_skipped=c["send_skipped"],
            bus_errors=c["bus_errors"],
            reopens=c["bus_reopens"],
            output_bus_received=c["output_bus_received"],
            decoded_by_message=Counter(c["decoded_by_message"]),
        )


class Daemon:
    """`python -m rollcan run --interface socketcan --channel vcan0 --config FILE`.

    Its figures come from the stats file the config names (`stats`), never its log.
    `output_channel`: where its frames go (the config's [output_bus]; default vcan0).
    """

    def __init__(self, config: Path, log: Path, stats: Path, output_channel: str = CHANNEL) -> None:
        self.config = config
        self.log = log
        self.stats = stats
        self.output_channel = output_channel
        self.process: subprocess.Popen | None = None

    def start(self, timeout: float = 240.0) -> None:
        """Start it and wait until its ROLLCAN_STATE frames (classical or FD) are out."""
        cmd = [sys.executable, "-m", "rollcan", "run", "--interface", "socketcan"]
        cmd += ["--channel", CHANNEL, "--config", str(self.config)]
        with self.log.open("w") as out:
            self.process = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT)
        state = [{"can_id": STATE_ID, "can_mask": 0x7FF}]
        with open_bus(self.output_channel, fd=True, can_filters=state) as bus:
            deadline = time.monotonic() + timeout
            while bus.recv(timeout=1.0) is None:
                if self.process.poll() is not None:
                    raise RuntimeError(
                        f"rollcan run exited {self.process.returncode}:\n{self.tail()}"
                    )
                if time.monotonic() > deadline:
                    raise TimeoutError(f"no ROLLCAN_STATE within {timeout} s:\n{self.tail()}")

    def alive(self) -> bool:
        """True while the process runs."""
        return self.process is not None and self.process.poll() is None

    def tail(self, lines: int = 30) -> str:
        """The last lines of its log."""
        return "\n".join(self.log.read_text(errors="replace").splitlines()[-lines:])

    def health(self) -> Health | None:
        """The stats file's figures now, or None before its first write."""
        try:
            return Health.from_stats(read_stats(self.stats))
        except FileNotFoundError:
            return None

    def next_health(self, timeout: float = 30.0) -> Health:
        """The figures of a write that began after this call (two writes from now).

        Its totals include everything up to a moment after this call.
        """
        now = self.health()
        seen = 0 if now is None else now.writes
        deadline = time.monotonic() + timeout
        # Two more writes: the first may have been half-way through its interval.
        while (h := self.health()) is None or h.writes < seen + 2:
            if not self.alive():
                raise RuntimeError(f"rollcan run exited:\n{self.tail()}")
            if time.monotonic() > deadline:
                raise TimeoutError(f"no new stats within {timeout} s:\n{self.tail()}")
            time.sleep(0.25)
        return h

    def terminate(self, timeout: float) -> tuple[int | None, float]:
        """SIGTERM; (exit status or None if still running after `timeout`, seconds taken)."""
        assert self.process is not None
        start = time.monotonic()
        self.process.send_signal(signal.SIGTERM)
        try:
            status = self.process.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            status = None
        return status, time.monotonic() - start

    def kill(self) -> None:
        """Make sure it is gone."""
        if self.alive():
            assert self.process is not None
            self.process.kill()
            self.process.wait(timeout=10)


def outputs(frames: list[can.Message]) -> list[can.Message]:
    """rollcan's own frames in a recording (three a step)."""
    return [f for f in frames if not f.is_extended_id and f.arbitration_id in OUTPUT_IDS]
