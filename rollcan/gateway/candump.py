"""A faster reader of candump -L .log files, giving python-can's LogReader's messages.

python-can's CanutilsLogReader parses each payload byte with its own int() call, which
dominates a long replay (docs/performance.md, "Notes"). This reader
parses a line by the same rules but the payload with bytearray.fromhex, and yields equal
can.Message objects (tests/perf/test_candump.py compares every field with python-can's on
files python-can wrote: standard, extended, remote, error and CAN FD frames, R/T
direction or none). A line it cannot parse raises ValueError, as python-can's does.

Given `only` (the (arbitration ID, extended) pairs a replay decodes), `CandumpLog` builds
messages only for those IDs, for error frames and for the file's first and last frame (a
replay's step clock starts and ends on them). Every other line is still checked against
the candump -L grammar, by one regular expression over a block of lines, and counted in
`skipped`; a block holding any line the expression does not take (blank, CAN FD, odd
spacing, a typo) is read line by line by the full parser, so nothing is skipped that
would not have parsed, and a bad line raises ValueError wherever it is.

`open_log` picks this reader for plain .log files and python-can's LogReader otherwise.
"""

from __future__ import annotations

import re
from collections.abc import Collection, Iterator
from pathlib import Path
from typing import BinaryIO

import can
from can.io.canutils import CAN_ERR_BUSERROR, CAN_ERR_FLAG, CANFD_BRS, CANFD_ESI

_Message = can.Message

BLOCK_BYTES = 1 << 20
"""Bytes read per block (about 22,000 lines of a classical CAN log)."""

_H = "[0-9A-Fa-f]"
_LINE = (
    rf"\(\d+\.\d+\) [^\s()]+ {_H}{{3}}(?:{_H}{{5}})?"
    rf"#(?:{_H}*|[Rr]\d*|#\d{_H}*)(?: [RTrt])?\n"
)
# Bytes, not str: the expressions run a third faster on bytes, and only the few lines
# that become messages are decoded.
_LINES = re.compile(_LINE.encode())
"""One ordinary candump -L line: a 3- or 8-digit ID, single spaces, nothing after."""


def _message(stamp: str, channel: str, frame: str, is_rx: bool, where: str) -> can.Message:
    """The can.Message of one line's fields, by python-can's CanutilsLogReader's rules."""
    can_id_string, sep, data = frame.partition("#")
    if not sep:
        raise ValueError(f"{where}: no '#' in the frame field {frame!r}")
    can_id = int(can_id_string, 16)
    timestamp = float(stamp[1:-1])
    chan: int | str = int(channel) if channel.isdigit() else channel
    if can_id & CAN_ERR_FLAG and can_id & CAN_ERR_BUSERROR:
        return _Message(timestamp=timestamp, is_error_frame=True)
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
    return _Message(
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


def parse_line(line: str, where: str = "candump log") -> can.Message | None:
    """The message of one candump -L line; None for a blank line; ValueError if malformed."""
    temp = line.strip()
    if not temp:
        return None
    fields = temp.split()
    if len(fields) == 4 and temp[-2:].lower() in (" r", " t"):
        stamp, channel, frame, direction = fields
        is_rx = direction.lower() == "r"
    elif len(fields) == 3 and temp[-2:].lower() not in (" r", " t"):
        stamp, channel, frame = fields
        is_rx = True
    else:
        raise ValueError(f"{where}: not a candump -L line: {line!r}")
    return _message(stamp, channel, frame, is_rx, where)


def read_candump(path: str | Path) -> Iterator[can.Message]:
    """Every frame of a candump -L .log file, as python-can's LogReader yields them."""
    with open(path) as file:
        for line in file:
            msg = parse_line(line, str(path))
            if msg is not None:
                yield msg


def _wanted_lines(only: Collection[tuple[int, bool]]) -> re.Pattern[bytes]:
    """Lines of the IDs in `only`, and of every 8-digit ID with the error or RTR flag.

    The ID text is matched exactly as candump and python-can write it (3 digits for a
    standard ID, 8 for an extended one, any case); flagged IDs are left to the full
    parser, which turns them into error frames or masks the flags off.
    """
    ids = sorted({f"{i:08X}" if extended else f"{i:03X}" for i, extended in only})
    alternatives = "|".join([*ids, f"[2-9A-Fa-f]{_H}{{7}}"])
    pattern = rf"(\(\d+\.\d+\)) ([^\s()]+) ((?i:{alternatives})#\S*)(?: ([RTrt]))?\n"
    return re.compile(pattern.encode())


def _blocks(file: BinaryIO, size: int) -> Iterator[tuple[bytes, bool]]:
    """(whole lines, is the last block) of a file, about `size` bytes at a time.

    A block of nothing but whitespace joins the one before, so the last block holds
    the file's last frame.
    """
    tail = b""
    block = file.read(size)
    while block:
        following = file.read(size)
        while following and not following.strip():
            block += following
            following = file.read(size)
        text = tail + block
        if following:
            cut = text.rfind(b"\n") + 1
            text, tail = text[:cut], text[cut:]
        elif not text.endswith(b"\n"):
            text += b"\n"  # the last line need not end in a newline
        if text:
            yield text, not following
        block = following


class CandumpLog:
    """Context manager and iterator over a candump -L .log file, like can.LogReader's.

    With `only`, messages are built for those (arbitration ID, extended) pairs only (see
    the module docstring); `skipped` counts the frames read but not yielded so far.
    """

    def __init__(
        self,
        path: str | Path,
        only: Collection[tuple[int, bool]] | None = None,
        block_bytes: int = BLOCK_BYTES,
    ) -> None:
        self.path = Path(path)
        self.skipped = 0
        self._only = frozenset(only) if only is not None else None
        self._wanted = _wanted_lines(only) if only is not None else None
        self._block_bytes = block_bytes

    def __enter__(self) -> CandumpLog:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    def __iter__(self) -> Iterator[can.Message]:
        if self._wanted is None:
            return read_candump(self.path)
        return self._selective(self._wanted)

    def _selective(self, wanted: re.Pattern[bytes]) -> Iterator[can.Message]:
        where = str(self.path)
        first = True
        with open(self.path, "rb") as file:
            for text, last in _blocks(file, self._block_bytes):
                rest, lines = _LINES.subn(b"", text)
                if rest:  # something unusual in this block: the full parser, line by line
                    yield from self._parsed(text, first, last)
                    first = first and not text.strip()
                    continue
                start, end = 0, len(text)
                built = 0
                if first:
                    start = text.index(b"\n") + 1
                    yield parse_line(text[:start].decode(), where)
                    built += 1
                    first = False
                if last and start < end:
                    end = text.rfind(b"\n", 0, end - 1) + 1
                for stamp, channel, frame, direction in wanted.findall(text, start, end):
                    is_rx = direction not in (b"T", b"t")
                    yield _message(stamp, channel.decode(), frame.decode(), is_rx, where)
                    built += 1
                if last and end < len(text):
                    yield parse_line(text[end:].decode(), where)
                    built += 1
                self.skipped += lines - built

    def _parsed(self, text: bytes, first: bool, last: bool) -> Iterator[can.Message]:
        """The kept messages of a block read by the full parser (ValueError if malformed)."""
        where = str(self.path)
        lines = (parse_line(line, where) for line in text.decode(errors="replace").splitlines())
        messages = [msg for msg in lines if msg is not None]
        only = self._only
        for i, msg in enumerate(messages):
            if (
                (msg.arbitration_id, msg.is_extended_id) in only
                or msg.is_error_frame
                or (first and i == 0)
                or (last and i == len(messages) - 1)
            ):
                yield msg
            else:
                self.skipped += 1


def open_log(
    path: str | Path, only: Collection[tuple[int, bool]] | None = None
) -> CandumpLog | can.LogReader:
    """A reader for any log python-can reads: CandumpLog for plain .log, else LogReader.

    `only` is a hint: CandumpLog then builds messages for those IDs only and counts the
    rest in its `skipped`; python-can's readers yield every frame.
    """
    path = Path(path)
    if path.suffix.lower() == ".log":
        return CandumpLog(path, only)
    return can.LogReader(path)
