"""A CAN log file for replay: refused up front if it cannot be one, read as far as it can
be, and every loss recorded with the file and the position.

    with LogFile("drive.asc", only=gateway.mapped_ids()) as log:
        for msg in log: ...
        log.report()      # format, bytes, frames, damage with positions and what was lost

Formats: candump -L .log (rollcan.gateway.candump), .asc, .blf, .csv, .trc (python-can's
readers), .mf4 (python-can's, with asammdf installed), and each of them gzip-compressed
(.log.gz, .asc.gz, ...). A file that does not exist, cannot be read, is empty, is not
gzip when it says so, or has an unknown suffix raises LogError before anything is read.

Damage is recorded, never raised:
- candump: a line that is not a candump -L frame is skipped (its line number kept) and
  the rest is read; a last line without a line end is reported (the file may be cut).
- python-can's readers: an exception (struct.error, zlib.error, EOFError, BadGzipFile,
  ValueError, ...) ends the reading there: the frames before it are used, the position
  (line, or byte of the file) and the bytes not read are reported. Lines their readers
  pass over without a word (a frame line they cannot parse) are counted as not read.
- .asc without its closing "End TriggerBlock", .blf shorter than its header says:
  the file was cut short; reported with the bytes missing where known.
"""

from __future__ import annotations

import importlib.util
import re
import zlib
from collections.abc import Collection, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

import can

from rollcan.gateway.candump import ByteFile, CandumpLog
from rollcan.offline.frame_blocks import CandumpColumns, FrameBlock, packed

FORMATS = (".log", ".asc", ".blf", ".csv", ".trc", ".mf4")
"""Suffixes rollcan replays; each may be followed by .gz."""

_TEXT_READERS: dict[str, type] = {".asc": can.ASCReader, ".csv": can.CSVReader}
_TEXT_READERS[".trc"] = can.TRCReader

_GZIP_MAGIC = b"\x1f\x8b"
MAX_LISTED = 1000
"""Damage entries listed one by one in the report; the rest are counted."""

# Lines a format's python-can reader skips without losing data: headers, comments, and
# the measurement's framing. Anything else it skips is counted as a line not read.
_BENIGN = {
    ".asc": re.compile(
        r"\s*($|//|date |base |(no )?internal events logged|begin triggerblock|"
        r"end triggerblock|\d+\.\d+\s+start of measurement)",
        re.IGNORECASE,
    ),
    ".trc": re.compile(r"\s*($|;)"),
    ".csv": re.compile(r"\s*($|timestamp,)"),
}


class LogError(ValueError):
    """A log that cannot be replayed at all; the message names the file and the reason."""


@dataclass(frozen=True, slots=True)
class Damage:
    """One place where data was lost: where (line N / byte N), what, and how much."""

    position: str
    what: str
    lost: str

    def as_dict(self) -> dict[str, str]:
        return {"position": self.position, "what": self.what, "lost": self.lost}


def log_format(path: Path) -> tuple[str, bool]:
    """(format suffix, gzip-compressed) of a log file's name; LogError if unknown."""
    suffixes = [s.lower() for s in path.suffixes]
    compressed = bool(suffixes) and suffixes[-1] == ".gz"
    fmt = (suffixes[-2] if len(suffixes) >= 2 else "") if compressed else path.suffix.lower()
    if fmt not in FORMATS:
        known = ", ".join(FORMATS)
        raise LogError(
            f"{path}: unknown log format {''.join(path.suffixes) or '(no suffix)'!r}; "
            f"rollcan replays {known} and each of them as .gz"
        )
    if fmt == ".mf4" and importlib.util.find_spec("asammdf") is None:
        raise LogError(f"{path}: reading .mf4 needs asammdf (pip install asammdf)")
    if fmt == ".mf4" and compressed:
        raise LogError(f"{path}: a compressed .mf4 is not supported; gunzip it first")
    return fmt, compressed


class TolerantGzip:
    """A gzip stream read to the last byte that can be decompressed, then the error.

    gzip.GzipFile raises EOFError for a stream cut short in the same read that would
    have returned the data before the cut, losing up to a whole read; here every
    decompressible byte is returned first, and the error comes with the next read.
    Multi-member files (concatenated gzip streams) are read member after member.
    """

    CHUNK = 1 << 16

    def __init__(self, raw: BinaryIO) -> None:
        self.raw = raw
        self._z = zlib.decompressobj(wbits=31)
        self._buffer = b""
        self._error: BaseException | None = None
        self._done = False

    def _fill(self, n: int) -> None:
        while (n < 0 or len(self._buffer) < n) and not self._done:
            chunk = self.raw.read(self.CHUNK)
            try:
                if not chunk:
                    if not self._z.eof:
                        raise EOFError("compressed file ended before the end of its stream")
                    self._done = True
                    return
                data = self._z.decompress(chunk)
                while self._z.eof and self._z.unused_data:  # the next member
                    rest = self._z.unused_data
                    self._z = zlib.decompressobj(wbits=31)
                    data += self._z.decompress(rest)
            except (zlib.error, EOFError) as exc:
                self._error, self._done = exc, True
                return
            self._buffer += data

    def _raise_pending(self) -> None:
        if self._error is not None and not self._buffer:
            error, self._error = self._error, None
            raise error

    def read(self, n: int = -1) -> bytes:
        self._fill(n)
        self._raise_pending()
        if n < 0:
            data, self._buffer = self._buffer, b""
        else:
            data, self._buffer = self._buffer[:n], self._buffer[n:]
        return data

    def readline(self) -> bytes:
        while b"\n" not in self._buffer and not self._done:
            self._fill(len(self._buffer) + self.CHUNK)
        self._raise_pending()
        cut = self._buffer.find(b"\n") + 1 or len(self._buffer)
        line, self._buffer = self._buffer[:cut], self._buffer[cut:]
        return line

    def __iter__(self) -> Iterator[bytes]:
        while line := self.readline():
            yield line

    def tell(self) -> int:
        """Bytes of the compressed file read so far."""
        return self.raw.tell()

    def close(self) -> None:
        self.raw.close()

    @property
    def closed(self) -> bool:
        return self.raw.closed

    def __enter__(self) -> TolerantGzip:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class _Counting:
    """A binary file that counts the bytes read from it and the lines of text it gives.

    As an iterator it gives text lines (UTF-8, undecodable bytes replaced) for python-can's
    text readers, keeping those not yet matched to a frame; `read` serves binary readers.
    """

    def __init__(self, raw: BinaryIO) -> None:
        self.raw = raw
        self.bytes = 0
        self.line = 0
        self.pending: list[tuple[int, str]] = []
        self.cut_short = False  # the last line read had no line end

    def __iter__(self) -> _Counting:
        return self

    def __next__(self) -> str:
        data = self.raw.readline()
        if not data:
            raise StopIteration
        self.bytes += len(data)
        self.line += 1
        self.cut_short = not data.endswith(b"\n")
        text = data.decode("utf-8", errors="replace")
        self.pending.append((self.line, text))
        return text

    def readline(self) -> str:
        try:
            return next(self)
        except StopIteration:
            return ""

    def read(self, n: int = -1) -> bytes:
        data = self.raw.read(n)
        self.bytes += len(data)
        return data

    def close(self) -> None:
        self.raw.close()

    @property
    def closed(self) -> bool:
        return self.raw.closed


class LogFile:
    """Iterator over a log's frames; `report()` says what was read and what was lost."""

    def __init__(self, path: str | Path, only: Collection[tuple[int, bool]] | None = None) -> None:
        self.path = Path(path)
        self.format, self.compressed = log_format(self.path)
        self.size = _check_readable(self.path, self.compressed)
        self.only = only
        self.frames = 0
        self.damage: list[Damage] = []
        self.damaged = 0  # entries, listed or not
        self.lines_not_read = 0
        self.bytes_unread: int | None = 0
        self._candump: CandumpLog | None = None
        self._counting: _Counting | None = None
        self._files: list[Any] = []
        self._raw: BinaryIO | None = None  # the file as opened, whose position is progress

    def __enter__(self) -> LogFile:
        return self

    def __exit__(self, *exc: object) -> None:
        for f in self._files:
            f.close()

    @property
    def skipped(self) -> int:
        """Frames read but not yielded (unmapped IDs of a candump log given `only`)."""
        return self._candump.skipped if self._candump is not None else 0

    @property
    def complete(self) -> bool:
        """True if the whole file was read and nothing in it was lost."""
        return not self.damaged and not self.lines_not_read

    def position(self) -> str:
        """Where the last frame yielded is in the file: 'line N' or 'frame N'."""
        if self._candump is not None:
            return f"line {self._candump.line_of_last()}"
        if self._counting is not None and self.format in _TEXT_READERS:
            return f"line {self._counting.line}"
        return f"frame {self.frames}"

    def __iter__(self) -> Iterator[can.Message]:
        if self.format == ".log":
            frames = self._read_candump()
        elif self.format == ".mf4":
            frames = self._read_with(can.MF4Reader, self.path)
        else:
            raw = self._open_raw()
            self._counting = _Counting(raw)
            reader = _TEXT_READERS.get(self.format, can.BLFReader)
            frames = self._read_with(reader, self._counting)
        for msg in frames:
            self.frames += 1
            yield msg

    def report(self) -> dict[str, Any]:
        """What was read and what was lost, for summary.json."""
        return {
            "file": str(self.path),
            "format": self.format + (".gz" if self.compressed else ""),
            "bytes": self.size,
            "frames": self.frames + self.skipped,
            "complete": self.complete,
            "lines_not_read": self.lines_not_read,
            "bytes_unread": self.bytes_unread,
            "damage": [d.as_dict() for d in self.damage],
            "damage_not_listed": self.damaged - len(self.damage),
        }

    # --- reading ------------------------------------------------------------------------

    def fraction_read(self) -> float | None:
        """How much of the file is read, by its bytes (0..1); None where that cannot be
        told (an MF4 file is read by asammdf)."""
        raw = self._raw
        if raw is None or self.size <= 0:
            return None
        try:
            return min(raw.tell() / self.size, 1.0)
        except (OSError, ValueError):  # closed: all of it was read
            return 1.0

    def _open_raw(self) -> BinaryIO:
        raw = open(self.path, "rb")  # noqa: SIM115 - closed in __exit__
        self._files.append(raw)
        self._raw = raw
        if not self.compressed:
            return raw
        self._gzip_raw = raw
        return TolerantGzip(raw)  # type: ignore[return-value]

    def _record(self, position: str, what: str, lost: str) -> None:
        self.damaged += 1
        if len(self.damage) < MAX_LISTED:
            self.damage.append(Damage(position, what, lost))

    def blocks(self) -> Iterator[FrameBlock]:
        """The frames as numpy blocks (rollcan.offline.frame_blocks), the same frames
        `iter` gives, with the same damage recorded; candump logs given `only` in bulk."""
        if self.format != ".log" or self.only is None:
            unit = "line" if self.format in _TEXT_READERS else "frame"
            yield from packed(iter(self), self._position_number, unit)
            return
        for block in self._read_candump(columns=True):
            self.frames += len(block)
            yield block

    def _position_number(self) -> int:
        if self._counting is not None and self.format in _TEXT_READERS:
            return self._counting.line
        return self.frames

    def _read_candump(self, columns: bool = False) -> Iterator[Any]:
        def bad_line(number: int, line: str, reason: str) -> None:
            self._record(f"line {number}", reason.split(": ", 2)[-1], "1 line")

        opener = self._open_candump
        log: CandumpLog
        if columns:
            assert self.only is not None  # blocks() takes this path only given `only`
            log = CandumpColumns(self.path, self.only, on_bad_line=bad_line, opener=opener)
        else:
            log = CandumpLog(self.path, self.only, on_bad_line=bad_line, opener=opener)
        self._candump = log
        try:
            yield from (log.blocks() if isinstance(log, CandumpColumns) else log)
        except Exception as exc:  # gzip and I/O errors: what was read is kept
            self.bytes_unread = None
            self._record(f"after line {log.line_of_last()}", _describe(exc), "the rest of the file")
            return
        if log.cut_short:
            self._record(
                f"line {log.line_of_last()}",
                "the last line has no line end: the file may be cut short",
                "unknown",
            )

    def _open_candump(self, path: Path) -> ByteFile:
        raw = path.open("rb")
        self._files.append(raw)
        self._raw = raw
        return TolerantGzip(raw) if self.compressed else raw

    def _read_with(self, reader_type: type, source: Any) -> Iterator[can.Message]:
        try:
            reader = reader_type(source)
        except Exception as exc:
            raise LogError(f"{self.path}: not a {self.format} file: {_describe(exc)}") from None
        self._files.append(_Stopping(reader))
        counting = self._counting
        try:
            for msg in reader:
                if counting is not None and counting.pending:
                    self._not_read(counting.pending[:-1])
                    counting.pending.clear()
                yield msg
        except Exception as exc:  # python-can's readers raise many kinds: all mean damage
            self._stopped(exc, self._where_stopped())
            return
        if counting is not None:
            self._not_read(counting.pending)
            counting.pending.clear()
        self._check_end(reader)

    def _where_stopped(self) -> str:
        c = self._counting
        if c is None:
            return f"after frame {self.frames}"
        where = f"line {max(c.line, 1)}" if self.format in _TEXT_READERS else f"byte {c.bytes}"
        if self.compressed:
            where += f" (uncompressed; byte {self._gzip_raw.tell()} of the file)"
        return where

    def _stopped(self, exc: BaseException, where: str) -> None:
        """Reading ended at an error: record it with what is left unread."""
        c = self._counting
        if c is None or self.compressed:
            # A damaged gzip stream: how much it held beyond the damage is unknown.
            self.bytes_unread = None
            lost = "the rest of the file (its size uncompressed is unknown)"
        else:
            left = max(self.size - c.bytes, 0)
            self.bytes_unread = left
            what = f"line {c.line} and " if self.format in _TEXT_READERS else ""
            lost = f"{what}the {left:,d} bytes after it (of {self.size:,d})"
        self._record(where, _describe(exc), lost)

    def _not_read(self, lines: list[tuple[int, str]]) -> None:
        """Lines the reader passed over: benign ones (headers, comments) or lost frames."""
        benign = _BENIGN.get(self.format)
        for number, text in lines:
            if benign is not None and benign.match(text):
                continue
            self.lines_not_read += 1
            self._record(f"line {number}", f"not read as a frame: {text.strip()[:80]!r}", "1 line")

    def _check_end(self, reader: Any) -> None:
        """The end of a file that read without error may still be missing."""
        c = self._counting
        if c is not None and c.cut_short:
            self._record(
                f"line {c.line}",
                "the last line has no line end: the file may be cut short",
                "unknown",
            )
        if self.format == ".asc" and not self._asc_closed():
            self._record(
                f"line {c.line if c else '?'}",
                "no 'End TriggerBlock' line: the file ends early (cut short?)",
                "unknown",
            )
        if self.format == ".blf" and not self.compressed:
            expected = getattr(reader, "file_size", 0)
            if expected > self.size:
                self.bytes_unread = expected - self.size
                self._record(
                    f"byte {self.size}",
                    f"the file is cut short: its header says {expected:,d} bytes",
                    f"{expected - self.size:,d} bytes",
                )

    def _asc_closed(self) -> bool:
        with open(self.path, "rb") as raw:
            if not self.compressed:
                raw.seek(max(self.size - 4096, 0))
                tail = raw.read()
            else:
                tail = b""
                stream = TolerantGzip(raw)
                try:
                    while chunk := stream.read(1 << 20):
                        tail = (tail + chunk)[-4096:]
                except (zlib.error, EOFError):
                    return False  # the damage itself is recorded already
        return b"end triggerblock" in tail.lower()


class _Stopping:
    """Closes a python-can reader (their `stop`) with the files."""

    def __init__(self, reader: Any) -> None:
        self.reader = reader

    def close(self) -> None:
        self.reader.stop()


def _check_readable(path: Path, compressed: bool) -> int:
    """The file's size; LogError if it is missing, unreadable, empty or not gzip."""
    try:
        if not path.exists():
            raise LogError(f"no such log file: {path}")
        if not path.is_file():
            raise LogError(f"{path}: not a file")
        with open(path, "rb") as f:
            head = f.read(2)
            size = path.stat().st_size
    except OSError as exc:
        raise LogError(f"{path}: cannot read: {exc.strerror or exc}") from None
    if size == 0:
        raise LogError(f"{path}: empty log file (0 bytes)")
    if compressed:
        if head != _GZIP_MAGIC:
            raise LogError(f"{path}: not a gzip file (it starts with {head!r}, not 1f 8b)")
        try:
            with path.open("rb") as raw:
                first = TolerantGzip(raw).read(1)
        except (OSError, EOFError, zlib.error) as exc:
            raise LogError(f"{path}: cannot decompress: {_describe(exc)}") from None
        if not first:
            raise LogError(f"{path}: empty log file (nothing inside the gzip stream)")
    return size


def _describe(exc: BaseException) -> str:
    text = str(exc)
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__
