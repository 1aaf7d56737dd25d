"""Shared pieces of scripts/bench: timing runs, one figure with its spread, the machine."""

from __future__ import annotations

import os
import platform
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib import metadata


@dataclass
class Figure:
    """One benchmark figure: the values of repeated runs in `unit`, and how they were got."""

    section: str
    name: str
    unit: str
    runs: list[float]
    note: str = ""
    extra: dict[str, float] = field(default_factory=dict)

    @property
    def median(self) -> float:
        return statistics.median(self.runs)

    @property
    def spread(self) -> str:
        """min..max over the runs ('1 run' when there was only one)."""
        if len(self.runs) == 1:
            return "1 run"
        return f"{fmt(min(self.runs))}..{fmt(max(self.runs))}"


def fmt(value: float) -> str:
    """A number with about three significant digits, thousands separated."""
    if value == 0 or not (abs(value) < 1e15):
        return f"{value:g}"
    if abs(value) >= 1000:
        return f"{value:,.0f}"
    if abs(value) >= 100:
        return f"{value:.0f}"
    if abs(value) >= 10:
        return f"{value:.1f}"
    if abs(value) >= 1:
        return f"{value:.2f}"
    return f"{value:.3g}"


def per_call_us(fn: Callable[[int], object], steps: int, repeats: int) -> list[float]:
    """Run fn(k) for k in range(steps), `repeats` times; microseconds per call of each run."""
    fn(0)
    for k in range(min(300, steps)):  # warm-up: caches, discretisations, branch history
        fn(k)
    runs = []
    for _ in range(repeats):
        start = time.perf_counter()
        for k in range(steps):
            fn(k)
        runs.append((time.perf_counter() - start) / steps * 1e6)
    return runs


def machine() -> dict[str, str]:
    """What the figures were measured on."""
    try:
        lscpu = subprocess.run(["lscpu"], capture_output=True, text=True, check=False).stdout
    except OSError:
        lscpu = ""
    fields = dict(line.split(":", 1) for line in lscpu.splitlines() if ":" in line and line.strip())
    versions = {}
    for dist in ("numpy", "scipy", "python-can", "cantools", "filterpy", "crccheck"):
        try:
            versions[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            versions[dist] = "-"
    load = os.getloadavg() if hasattr(os, "getloadavg") else (0.0, 0.0, 0.0)
    return {
        "cpu": fields.get("Model name", platform.processor()).strip(),
        "cores": f"{os.cpu_count()} logical CPUs "
        f"({fields.get('Core(s) per socket', '?').strip()} cores/socket, "
        f"{fields.get('Thread(s) per core', '?').strip()} thread/core)",
        "hypervisor": fields.get("Hypervisor vendor", "none").strip(),
        "os": f"{platform.system()} {platform.release()}",
        "python": f"{platform.python_implementation()} {sys.version.split()[0]}",
        "libraries": ", ".join(f"{k} {v}" for k, v in versions.items()),
        "load average at start": " ".join(f"{x:.2f}" for x in load),
    }
