"""Where a log ends, read without reading the log: for the progress of a replay."""

from __future__ import annotations

import re
from pathlib import Path

import can

_STAMP = re.compile(rb"\s*\((\d+(?:\.\d+)?)\)")
TAIL_BYTES = 4096
"""Bytes read from a candump log's end for its last line."""


def last_stamp(path: Path) -> float | None:
    """The last frame's timestamp (s) of a candump -L .log file (its last lines) or a BLF
    file (its header's stop time); None for any other file, a compressed one or one that
    cannot be read so."""
    suffix = path.suffix.lower()
    try:
        if suffix == ".log":
            with path.open("rb") as file:
                size = file.seek(0, 2)
                file.seek(max(size - TAIL_BYTES, 0))
                tail = file.read()
            for line in reversed(tail.splitlines()):
                match = _STAMP.match(line)
                if match:
                    return float(match.group(1))
            return None
        if suffix == ".blf":
            reader = can.BLFReader(path)
            try:
                return float(reader.stop_timestamp)
            finally:
                reader.stop()
    except (OSError, ValueError, can.CanError):
        return None
    return None
