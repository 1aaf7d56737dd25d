"""A log's frames as blocks of numpy arrays, for the columnar replay.

A `FrameBlock` holds, in file order, the frames a replay's clock sees: the recorded
stamp, ID, payload and where each is in the file. Frames a numpy array cannot carry as
they are (error, remote and CAN FD frames, payloads over 8 bytes) are also kept as the
can.Message the reader gave (`messages`), for the gateway's per-frame path.

candump -L logs are read in bulk (`CandumpColumns`): a block of lines whose every line is
an ordinary data frame (checked by the shape of each line, its characters' classes) is
parsed with numpy, and yields exactly the frames `rollcan.gateway.candump.CandumpLog`
builds from it (the mapped IDs, flagged 29-bit IDs, the file's first and last lines); any
other block is read by CandumpLog itself. Other formats come from python-can's readers,
message by message, packed into blocks.
"""

from __future__ import annotations

import re
from collections.abc import Collection, Iterable, Iterator
from dataclasses import dataclass, field

import can
import numpy as np

from rollcan.gateway.candump import CandumpLog, parse_line

BLOCK_FRAMES = 1 << 16
"""Frames per block packed from python-can's readers."""


@dataclass
class FrameBlock:
    """Frames in file order: stamps s, IDs, payloads (zero past `length`), positions."""

    stamp: np.ndarray  # float64, as recorded
    arbitration_id: np.ndarray  # int64
    extended: np.ndarray  # bool
    length: np.ndarray  # int64, payload bytes
    data: np.ndarray  # (n, 8) uint8
    position: np.ndarray  # int64: line (candump, text formats) or frame number
    messages: dict[int, can.Message] = field(default_factory=dict)
    """Index -> the reader's message, for frames only the per-frame path takes."""
    unit: str = "line"
    """What `position` counts: "line" or "frame"."""

    def __len__(self) -> int:
        return int(self.stamp.size)

    def where(self, i: int) -> str:
        """Frame i's place in the file, as LogFile.position() says it."""
        return f"{self.unit} {int(self.position[i])}"


def _plain(msg: can.Message) -> bool:
    return not (msg.is_error_frame or msg.is_remote_frame or msg.is_fd or len(msg.data) > 8)


def block_of(messages: list[can.Message], positions: list[int], unit: str) -> FrameBlock:
    """A FrameBlock of reader messages (the odd ones kept as messages too)."""
    n = len(messages)
    data = np.zeros((n, 8), dtype=np.uint8)
    length = np.zeros(n, dtype=np.int64)
    odd: dict[int, can.Message] = {}
    for i, msg in enumerate(messages):
        payload = bytes(msg.data)
        length[i] = len(payload)
        if _plain(msg):
            data[i, : len(payload)] = np.frombuffer(payload, dtype=np.uint8)
        else:
            odd[i] = msg
    return FrameBlock(
        stamp=np.array([m.timestamp for m in messages], dtype=np.float64),
        arbitration_id=np.array([m.arbitration_id for m in messages], dtype=np.int64),
        extended=np.array([m.is_extended_id for m in messages], dtype=bool),
        length=length,
        data=data,
        position=np.array(positions, dtype=np.int64),
        messages=odd,
        unit=unit,
    )


def packed(
    messages: Iterable[can.Message], position, unit: str, size: int = BLOCK_FRAMES
) -> Iterator[FrameBlock]:
    """Blocks of `size` messages; `position()` gives the number of the one just read."""
    batch: list[can.Message] = []
    where: list[int] = []
    for msg in messages:
        batch.append(msg)
        where.append(position())
        if len(batch) == size:
            yield block_of(batch, where, unit)
            batch, where = [], []
    if batch:
        yield block_of(batch, where, unit)


# --- candump -L in bulk ---------------------------------------------------------------

_HEX = b"0123456789abcdefABCDEF"
_CLASSES = bytes(ord("h") if c in _HEX else c for c in range(256))
"""Hex digits -> 'h', every other byte itself: a line's shape."""
_PLAIN_SHAPE = re.compile(rb"\(h+\.h+\) [^\s().]+ (?:hhh|hhhhhhhh)#(?:hh){0,8}(?: [RTrt])?")
"""An ordinary data frame's shape (a channel without '.'): every such line is one
rollcan.gateway.candump._LINES takes, once its stamp is digits only."""
_HEX_VALUE = np.full(256, 0, dtype=np.int64)
for _c in _HEX:
    _HEX_VALUE[_c] = int(chr(_c), 16)
_ID_WEIGHTS = 16 ** np.arange(7, -1, -1, dtype=np.int64)
_MAX_EXACT = 2**53  # integers up to here are exact float64s


def _plain_block(text: bytes) -> bool:
    """True if every line of `text` (whole lines) is an ordinary data frame."""
    pieces = text.translate(_CLASSES).split(b"\n")
    shapes = set(pieces[:-1])  # the text ends with a line end: the last piece is empty
    if pieces[-1] or not shapes or not all(_PLAIN_SHAPE.fullmatch(s) for s in shapes):
        return False
    # A stamp holding a hex letter has the shape of digits: with the digits and dots gone,
    # only an all-digit stamp leaves "()" (no other field holds a parenthesis).
    return text.translate(None, b"0123456789.").count(b"()") == len(pieces) - 1


def _digits(buf: np.ndarray, first: np.ndarray, width: int) -> np.ndarray:
    """The decimal numbers of `width` digits starting at `first` (int64)."""
    cols = buf[first[:, None] + np.arange(width)].astype(np.int64) - 48
    return cols @ (10 ** np.arange(width - 1, -1, -1, dtype=np.int64))


def _stamps(
    text: bytes, buf: np.ndarray, start: np.ndarray, dot: np.ndarray, close: np.ndarray
) -> np.ndarray:
    """float(stamp) of each line: digits as one integer over a power of ten (both exact,
    so the division rounds as float() does), float() itself past 2**53."""
    int_w, frac_w = dot - start - 1, close - dot - 1
    out = np.empty(start.size, dtype=np.float64)
    widths = int_w * 64 + frac_w
    for combined in np.unique(widths).tolist():
        a, b = divmod(combined, 64)
        rows = np.flatnonzero(widths == combined)
        if a + b > 18:  # past int64
            exact = np.zeros(rows.size, dtype=bool)
            whole = np.zeros(rows.size, dtype=np.int64)
        else:
            whole = _digits(buf, start[rows] + 1, a) * 10**b + _digits(buf, dot[rows] + 1, b)
            exact = whole < _MAX_EXACT
        out[rows] = whole.astype(np.float64) / float(10**b)
        for r in rows[~exact].tolist():
            out[r] = float(text[start[r] + 1 : close[r]])
    return out


class CandumpColumns(CandumpLog):
    """CandumpLog's frames as FrameBlocks (`blocks()`), plain blocks parsed with numpy."""

    def __init__(self, path, only: Collection[tuple[int, bool]], **kwargs) -> None:
        super().__init__(path, only, **kwargs)
        self._keys = np.array(sorted(i + (1 << 32 if ext else 0) for i, ext in only), np.int64)

    def blocks(self) -> Iterator[FrameBlock]:
        assert self._wanted is not None
        for text, base, first, last in self._text_blocks():
            block = self._columns(text, base, first, last) if _plain_block(text) else None
            if block is None:
                messages, positions = [], []
                for msg in self._block_messages(self._wanted, text, base, first, last):
                    messages.append(msg)
                    positions.append(self.line_of_last())
                block = block_of(messages, positions, "line")
            if len(block):
                yield block

    def _columns(self, text: bytes, base: int, first: bool, last: bool) -> FrameBlock | None:
        buf = np.frombuffer(text, dtype=np.uint8)
        end = np.flatnonzero(buf == 10)
        start = np.empty_like(end)
        start[0] = 0
        start[1:] = end[:-1] + 1
        hashes = np.flatnonzero(buf == 35)
        close = np.flatnonzero(buf == 41)
        dots = np.flatnonzero(buf == 46)
        if not hashes.size == close.size == dots.size == end.size:
            return None
        short = buf[hashes - 4] == 32  # "... 123#": a standard ID
        digits = _HEX_VALUE[buf[hashes[:, None] - 8 + np.arange(8)]]
        ident = np.where(short, digits[:, 5:] @ _ID_WEIGHTS[5:], digits @ _ID_WEIGHTS)
        key = ident + np.where(short, 0, 1 << 32)
        keep = np.isin(key, self._keys)
        keep |= ~short & (ident > 0x1FFFFFFF)  # error and RTR flags: CandumpLog's parser
        if first:
            keep[0] = True
        if last:
            keep[-1] = True
        rows = np.flatnonzero(keep)
        self.skipped += int(end.size - rows.size)
        if rows.size:
            self._at = (base, text, int(start[rows[-1]]))
        s, e, h = start[rows], end[rows], hashes[rows]
        direction = buf[e - 2] == 32
        n_bytes = (e - h - 1 - 2 * direction) // 2
        data = np.zeros((rows.size, 8), dtype=np.uint8)
        for n in np.unique(n_bytes).tolist():
            sel = np.flatnonzero(n_bytes == n)
            if n:
                nib = _HEX_VALUE[buf[h[sel, None] + 1 + np.arange(2 * n)]]
                data[sel, :n] = (nib[:, 0::2] * 16 + nib[:, 1::2]).astype(np.uint8)
        block = FrameBlock(
            stamp=_stamps(text, buf, s, dots[rows], close[rows]),
            arbitration_id=ident[rows],
            extended=~short[rows],
            length=n_bytes,
            data=data,
            position=base + rows + 1,
        )
        where = str(self.path)
        for i in np.flatnonzero(block.extended & (block.arbitration_id > 0x1FFFFFFF)).tolist():
            line = text[s[i] : e[i]].decode()
            msg = parse_line(line, f"{where}: line {block.position[i]}")
            assert msg is not None  # a frame line: the pattern matched it
            block.messages[i] = msg
        return block
