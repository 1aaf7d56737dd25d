"""The one way rollcan writes a file, and the one way it reads back a file it wrote.

`write_atomic`: a new file made by `tempfile.mkstemp` in the target's folder (O_CREAT |
O_EXCL, so never a file or symlink someone put there), written, given its mode, fsync'd,
then `os.replace`d over the target. A reader sees the old file or the new one, never half
of one; a symlink at the target is replaced, never written through.

`read_regular`: the file opened without blocking (a FIFO does not hang the caller), checked
with fstat on that open file (no race between a check and the open) to be a regular file,
and read up to a size cap (a file that grows while it is read is refused too).
"""

from __future__ import annotations

import contextlib
import os
import stat
import tempfile
from pathlib import Path

_KINDS = {
    stat.S_IFIFO: "a FIFO",
    stat.S_IFCHR: "a character device",
    stat.S_IFBLK: "a block device",
    stat.S_IFSOCK: "a socket",
    stat.S_IFDIR: "a directory",
}


class UnsafeFile(OSError):
    """A file rollcan will not read: not a regular file, or larger than it can be."""


def write_atomic(path: str | Path, data: str | bytes, mode: int = 0o644) -> None:
    """Replace `path` by a file holding `data` (str: UTF-8), with permissions `mode`.

    OSError if it cannot be written; the target is then as it was and no temporary file
    is left behind.
    """
    path = Path(path)
    raw = data.encode() if isinstance(data, str) else data
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(raw)
            f.flush()
            os.fchmod(f.fileno(), mode)  # explicit: mkstemp's 0600 and the umask are not it
            os.fsync(f.fileno())  # the data on disk before the rename makes it the file
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    _fsync_folder(path.parent)


def _fsync_folder(folder: Path) -> None:
    """Make the rename itself durable (some file systems cannot sync a folder: skipped)."""
    try:
        fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def read_regular(path: str | Path, limit: int) -> bytes:
    """The bytes of `path`, a regular file of at most `limit` bytes (a symlink to one is
    followed). FileNotFoundError if there is none; UnsafeFile, naming the file and what it
    is, if it is not a regular file or is larger; another OSError if it cannot be read."""
    path = Path(path)
    # O_NONBLOCK: opening a FIFO for reading would wait for a writer, forever.
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC | os.O_NOCTTY)
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            kind = _KINDS.get(stat.S_IFMT(st.st_mode), "not a file")
            raise UnsafeFile(f"{path}: not a regular file but {kind}")
        if st.st_size > limit:
            raise UnsafeFile(f"{path}: larger than {_size(limit)} ({_size(st.st_size)})")
        chunks, total = [], 0
        while chunk := os.read(fd, 1 << 16):
            chunks.append(chunk)
            total += len(chunk)
            if total > limit:  # it grew since the fstat
                raise UnsafeFile(f"{path}: larger than {_size(limit)}")
        return b"".join(chunks)
    finally:
        os.close(fd)


def _size(n: int) -> str:
    return f"{n / (1 << 20):g} MiB" if n >= 1 << 20 else f"{n:,d} bytes"
