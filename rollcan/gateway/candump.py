"""A faster reader of candump -L .log files, giving python-can's LogReader's messages.

python-can's CanutilsLogReader parses each payload byte with its own int() call, which
dominates a long replay (docs/performance.md, "Notes"). This reader
parses a line by the same rules but the payload with bytearray.fromhex, and yields equal
can.Message objects (tests/equivalence/test_candump.py compares every field with python-can's on
files python-can wrote: standard, extended, remote, error and CAN FD frames, R/T
direction or none). A line it cannot parse raises ValueError, as python-can's does.

Given `only` (the (arbitration ID, extended) pairs a replay decodes), `CandumpLog` builds
messages only for those IDs, for error frames and for the file's first and last frame (a
replay's step clock starts and ends on them). Every other line is still checked against
the candump -L grammar, by one regular expression over a block of lines, and counted in
`skipped`; a block holding any line the expression does not take (blank, CAN FD, odd
spacing, a typo) is read line by line by the full parser, so nothing is skipped that
would not have parsed, and a bad line raises ValueError (naming the file and the line)
wherever it is; with `on_bad_line`, it is reported there instead and skipped, and the
rest of the file is read. `line_of_last()` gives the line of the last message yielded.
A .log.gz file is read through gzip the same way.

`open_log` picks this reader for .log and .log.gz files and python-can's LogReader
otherwise.
"""

from __future__ import annotations

import gzip
import re
from collections.abc import Callable, Collection, Iterator
from pathlib import Path
from types import TracebackType
from typing import BinaryIO, Protocol

import can
from can.io.canutils import CAN_ERR_BUSERROR, CAN_ERR_FLAG, CANFD_BRS, CANFD_ESI
from can.io.generic import MessageReader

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


def _message(stamp: str | bytes, channel: str, frame: str, is_rx: bool, where: str) -> can.Message:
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


BadLine = Callable[[int, str, str], None]
"""Told of a line that is not a candump -L frame: (line number, the line, what is wrong)."""


def _frame_line(line: bytes, where: str) -> can.Message:
    """The message of a line the block's pattern matched as a frame line."""
    msg = parse_line(line.decode(), where)
    assert msg is not None  # not blank: the pattern matched a frame
    return msg


def parse_line(line: str, where: str = "candump log") -> can.Message | None:
    """The message of one candump -L line; None for a blank line; ValueError if malformed.

    The error names `where` (the file and line) and the line itself.
    """
    try:
        return _parse_line(line, where)
    except ValueError as exc:
        if str(exc).startswith(where):
            raise
        raise ValueError(f"{where}: {exc}: {line.strip()!r}") from None


def _parse_line(line: str, where: str) -> can.Message | None:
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


def read_candump(path: str | Path, on_bad_line: BadLine | None = None) -> Iterator[can.Message]:
    """Every frame of a candump -L .log file, as python-can's LogReader yields them.

    A malformed line raises ValueError, or with `on_bad_line` is reported and skipped.
    """
    return iter(CandumpLog(path, on_bad_line=on_bad_line))


class ByteFile(Protocol):
    """What the reader needs of an opened log: read(n) bytes, lines, a context manager."""

    def read(self, n: int = -1, /) -> bytes: ...

    def __iter__(self) -> Iterator[bytes]: ...

    def __enter__(self) -> ByteFile: ...

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
        /,
    ) -> None: ...


def _open_binary(path: Path) -> BinaryIO:
    """The file's bytes; decompressed if it is a .gz file."""
    if path.suffix.lower() == ".gz":
        return gzip.open(path, "rb")  # type: ignore[return-value]
    return open(path, "rb")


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


def _blocks(file: ByteFile, size: int) -> Iterator[tuple[bytes, bool, bool]]:
    """(whole lines, is the last block, its last line had no line end) of a file, about
    `size` bytes at a time.

    A block of nothing but whitespace joins the one before, so the last block holds
    the file's last frame. A read that fails ends the blocks: the ones before it are
    yielded (the last of them as the last), then its error is raised.
    """
    tail = b""
    block = file.read(size)
    error: Exception | None = None
    while block:
        try:
            following = file.read(size)
            while following and not following.strip():
                block += following
                following = file.read(size)
        except Exception as exc:  # a damaged (gzip) stream: its blocks so far go first
            error, following = exc, b""
        text = tail + block
        cut_short = False
        if following:
            cut = text.rfind(b"\n") + 1
            text, tail = text[:cut], text[cut:]
        elif not text.endswith(b"\n"):
            text += b"\n"  # the last line need not end in a newline
            cut_short = True
        if text:
            yield text, not following, cut_short
        block = following
    if error is not None:
        raise error


class CandumpLog:
    """Context manager and iterator over a candump -L .log file, like can.LogReader's.

    With `only`, messages are built for those (arbitration ID, extended) pairs only (see
    the module docstring); `skipped` counts the frames read but not yielded so far.
    `opener` opens the file as bytes (default: open, or gzip.open for .gz).
    """

    def __init__(
        self,
        path: str | Path,
        only: Collection[tuple[int, bool]] | None = None,
        block_bytes: int = BLOCK_BYTES,
        on_bad_line: BadLine | None = None,
        opener: Callable[[Path], ByteFile] | None = None,
    ) -> None:
        self.path = Path(path)
        self.skipped = 0
        self.cut_short = False
        """True once the file's last line turned out to have no line end."""
        self._only = frozenset(only) if only is not None else None
        self._wanted = _wanted_lines(only) if only is not None else None
        self._block_bytes = block_bytes
        self._on_bad_line = on_bad_line
        self._open = opener or _open_binary
        self._lines_before = 0  # lines in the blocks before the current one
        self._at: tuple[int, bytes, int] = (0, b"", 0)  # (lines before, block, offset)

    def __enter__(self) -> CandumpLog:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    def __iter__(self) -> Iterator[can.Message]:
        if self._wanted is None:
            return self._every()
        return self._selective(self._wanted)

    def _every(self) -> Iterator[can.Message]:
        """Every message, line by line (no `only`)."""
        with self._open(self.path) as file:
            number = 0
            for number, raw in enumerate(file, 1):
                self.cut_short = not raw.endswith(b"\n")
                for msg, _ in self._lines(raw + b"\n" if self.cut_short else raw, number - 1):
                    self._at = (number - 1, b"", 0)
                    yield msg

    def line_of_last(self) -> int:
        """The line number (1-based) of the last message yielded (with `only`)."""
        base, text, offset = self._at
        return base + text.count(b"\n", 0, offset) + 1

    def _selective(self, wanted: re.Pattern[bytes]) -> Iterator[can.Message]:
        for text, base, first, last in self._text_blocks():
            yield from self._block_messages(wanted, text, base, first, last)

    def _text_blocks(self) -> Iterator[tuple[bytes, int, bool, bool]]:
        """(whole lines, lines before them, holds the file's first line, is the last)."""
        first = True
        with self._open(self.path) as file:
            for text, last, cut in _blocks(file, self._block_bytes):
                self.cut_short = cut
                base = self._lines_before
                yield text, base, first, last
                first = first and not text.strip()
                self._lines_before = base + text.count(b"\n")

    def _block_messages(
        self, wanted: re.Pattern[bytes], text: bytes, base: int, first: bool, last: bool
    ) -> Iterator[can.Message]:
        """The kept messages of one block (the rest counted in `skipped`)."""
        where = str(self.path)
        rest, lines = _LINES.subn(b"", text)
        if rest:  # something unusual in this block: the full parser, line by line
            yield from self._parsed(text, base, first, last)
            return
        start, end = 0, len(text)
        built = 0
        if first:
            start = text.index(b"\n") + 1
            self._at = (base, text, 0)
            yield _frame_line(text[:start], f"{where}: line {base + 1}")
            built += 1
        if last and start < end:
            end = text.rfind(b"\n", 0, end - 1) + 1
        for m in wanted.finditer(text, start, end):
            stamp, channel, frame, direction = m.groups()
            is_rx = direction not in (b"T", b"t")
            self._at = (base, text, m.start())
            yield _message(stamp, channel.decode(), frame.decode(), is_rx, where)
            built += 1
        if last and end < len(text):
            self._at = (base, text, end)
            yield _frame_line(text[end:], f"{where}: line {self.line_of_last()}")
            built += 1
        self.skipped += lines - built

    def _lines(self, text: bytes, base: int) -> Iterator[tuple[can.Message, int]]:
        """(message, line number) of a block's lines; bad lines raise or are reported."""
        where = str(self.path)
        lines = text.split(b"\n")[:-1]  # the block ends in a line end
        for number, raw in enumerate(lines, base + 1):
            line = raw.decode(errors="replace")
            try:
                msg = parse_line(line, f"{where}: line {number}")
            except ValueError as exc:
                if self._on_bad_line is None:
                    raise
                self._on_bad_line(number, line, str(exc))
                continue
            if msg is not None:
                yield msg, number

    def _parsed(self, text: bytes, base: int, first: bool, last: bool) -> Iterator[can.Message]:
        """The kept messages of a block read by the full parser, one line at a time.

        One message is held back: the block's last one is kept if it is the file's last.
        """
        only = self._only
        assert only is not None  # blocks are parsed by the selective reader only
        held: tuple[can.Message, int] | None = None
        index = 0
        for item in self._lines(text, base):
            if held is not None:
                yield from self._keep(held, only, first and index == 0, False)
                index += 1
            held = item
        if held is not None:
            yield from self._keep(held, only, first and index == 0, last)

    def _keep(
        self,
        item: tuple[can.Message, int],
        only: Collection[tuple[int, bool]],
        is_first: bool,
        is_last: bool,
    ) -> Iterator[can.Message]:
        msg, number = item
        if (
            (msg.arbitration_id, msg.is_extended_id) in only
            or msg.is_error_frame
            or is_first
            or is_last
        ):
            self._at = (number - 1, b"", 0)
            yield msg
        else:
            self.skipped += 1


def open_log(
    path: str | Path, only: Collection[tuple[int, bool]] | None = None
) -> CandumpLog | MessageReader:
    """A reader for any log python-can reads: CandumpLog for plain .log, else LogReader.

    `only` is a hint: CandumpLog then builds messages for those IDs only and counts the
    rest in its `skipped`; python-can's readers yield every frame.
    """
    path = Path(path)
    if path.suffix.lower() == ".log" or "".join(path.suffixes[-2:]).lower() == ".log.gz":
        return CandumpLog(path, only)
    return can.LogReader(path)
