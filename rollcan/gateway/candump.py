"""A faster reader of candump -L .log files, giving python-can's LogReader's messages.

python-can's CanutilsLogReader parses each payload byte with its own int() call: about
4 us a frame on the bench machine, 28 s of a one-hour log at 2,000 frames/s. This reader
parses a line by the same rules but the payload with bytearray.fromhex, and yields equal
can.Message objects (tests/perf/test_candump.py compares every field with python-can's on
files python-can wrote: standard, extended, remote, error and CAN FD frames, R/T
direction or none). A line it cannot parse raises ValueError, as python-can's does.
`open_log` picks it for plain .log files and python-can's LogReader for anything else.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import can
from can.io.canutils import CAN_ERR_BUSERROR, CAN_ERR_FLAG, CANFD_BRS, CANFD_ESI

_Message = can.Message


def read_candump(path: str | Path) -> Iterator[can.Message]:
    """The frames of a candump -L .log file, as python-can's LogReader yields them."""
    with open(path) as file:
        for line in file:
            temp = line.strip()
            if not temp:
                continue
            fields = temp.split()
            if len(fields) == 4 and temp[-2:].lower() in (" r", " t"):
                stamp, channel, frame, direction = fields
                is_rx = direction.lower() == "r"
            elif len(fields) == 3 and temp[-2:].lower() not in (" r", " t"):
                stamp, channel, frame = fields
                is_rx = True
            else:
                raise ValueError(f"{path}: not a candump -L line: {line!r}")
            can_id_string, sep, data = frame.partition("#")
            if not sep:
                raise ValueError(f"{path}: no '#' in {line!r}")
            can_id = int(can_id_string, 16)
            timestamp = float(stamp[1:-1])
            chan: int | str = int(channel) if channel.isdigit() else channel
            if can_id & CAN_ERR_FLAG and can_id & CAN_ERR_BUSERROR:
                yield _Message(timestamp=timestamp, is_error_frame=True)
                continue
            is_fd = brs = esi = False
            if data and data[0] == "#":
                is_fd = True
                fd_flags = int(data[1])
                brs, esi = bool(fd_flags & CANFD_BRS), bool(fd_flags & CANFD_ESI)
                data = data[2:]
            is_remote = bool(data) and data[0] in "rR"
            if is_remote:
                dlc, payload = (int(data[1:]) if len(data) > 1 else 0), None
            elif len(data) % 2:  # odd digit count: python-can parses the lone last digit
                dlc = len(data) // 2
                payload = bytearray(int(data[i : i + 2], 16) for i in range(0, len(data), 2))
            else:
                dlc, payload = len(data) // 2, bytearray.fromhex(data)
            yield _Message(
                timestamp=timestamp,
                arbitration_id=can_id & 0x1FFFFFFF,
                is_extended_id=len(can_id_string) > 3,
                is_remote_frame=is_remote,
                is_fd=is_fd,
                is_rx=is_rx,
                bitrate_switch=brs,
                error_state_indicator=esi,
                dlc=dlc,
                data=payload,
                channel=chan,
            )


class _CandumpLog:
    """Context manager and iterator over a .log file, like can.LogReader's."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def __enter__(self) -> Iterator[can.Message]:
        return read_candump(self.path)

    def __exit__(self, *exc: object) -> None:
        return None


def open_log(path: str | Path) -> _CandumpLog | can.LogReader:
    """A reader for any log python-can reads: this module's for plain .log, else LogReader."""
    path = Path(path)
    if path.suffix.lower() == ".log":
        return _CandumpLog(path)
    return can.LogReader(path)
