"""`rollcan run` as a child process on vcan0, and its health lines as numbers."""

from __future__ import annotations

import re
import signal
import subprocess
import sys
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import can

from tests.vm.canbus import CHANNEL, open_bus

STATE_ID, WARNING_ID = 0x3A0, 0x3A1

_RATES = {name: re.compile(rf"\b{name} ([\d.]+)/s") for name in ("rx", "tx", "steps")}
_TOTALS = {
    name: re.compile(rf"\b{name} (\d+)\b")
    for name in (
        "decoded",
        "ignored",
        "error_frames",
        "overruns",
        "send_errors",
        "send_skipped",
        "bus_errors",
        "reopens",
    )
}
_REJECTED = re.compile(r"\brejected (\S+)")
"""Fields of the daemon's health line (rollcan.gateway.counts.summary), each on its own:
the line is for people and gains fields, so nothing here depends on their order."""


@dataclass(frozen=True)
class Health:
    """One health line of the daemon's log: rates per s, totals since start."""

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

    @classmethod
    def parse(cls, line: str) -> Health | None:
        """The health figures in `line`, or None if it is not a health line.

        Raises ValueError for a health line that lacks a field this suite reads.
        """
        if "health: " not in line:
            return None
        line = line.split("health: ", 1)[1]
        found = {}
        for name, pattern in {**_RATES, **_TOTALS, "rejected": _REJECTED}.items():
            m = pattern.search(line)
            if m is None:
                raise ValueError(f"health line without {name!r}: {line}")
            found[name] = m[1]
        rejected: Counter[str] = Counter()
        reasons = found.pop("rejected")
        if reasons != "0":
            for item in reasons.split(","):
                reason, count = item.split("=")
                rejected[reason] = int(count)
        rates = {k: float(found.pop(k)) for k in _RATES}
        return cls(rejected=rejected, **rates, **{k: int(v) for k, v in found.items()})


class Daemon:
    """`python -m rollcan run --interface socketcan --channel vcan0 --config FILE`."""

    def __init__(self, config: Path, log: Path) -> None:
        self.config = config
        self.log = log
        self.process: subprocess.Popen | None = None
        self._read = 0
        self._partial = ""
        self._health: list[Health] = []

    def start(self, timeout: float = 240.0) -> None:
        """Start it and wait until its ROLLCAN_STATE frames are on the bus."""
        cmd = [sys.executable, "-m", "rollcan", "run", "--interface", "socketcan"]
        cmd += ["--channel", CHANNEL, "--config", str(self.config)]
        with self.log.open("w") as out:
            self.process = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT)
        with open_bus(can_filters=[{"can_id": STATE_ID, "can_mask": 0x7FF}]) as bus:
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

    def health_lines(self) -> list[Health]:
        """Every health line so far (reads only what was added since the last call)."""
        with self.log.open(errors="replace") as f:
            f.seek(self._read)
            text = self._partial + f.read()
            self._read = f.tell()
        *lines, self._partial = text.split("\n")
        self._health += [h for line in lines if (h := Health.parse(line)) is not None]
        return list(self._health)

    def next_health(self, after: int | None = None, timeout: float = 30.0) -> Health:
        """A health line written after the `after`-th (default: after the ones so far).

        The line's totals include everything up to a moment after this call.
        """
        seen = len(self.health_lines()) if after is None else after
        deadline = time.monotonic() + timeout
        # Two more lines: the first may have been half-way through its interval.
        while len(lines := self.health_lines()) < seen + 2:
            if not self.alive():
                raise RuntimeError(f"rollcan run exited:\n{self.tail()}")
            if time.monotonic() > deadline:
                raise TimeoutError(f"no new health line within {timeout} s:\n{self.tail()}")
            time.sleep(0.25)
        return lines[-1]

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
    """rollcan's own frames in a recording."""
    return [
        f for f in frames if not f.is_extended_id and f.arbitration_id in (STATE_ID, WARNING_ID)
    ]
