"""The one way rollcan writes a file, and the one way it reads back a file it wrote.

`write_atomic`: a new file made by `tempfile.mkstemp` in the target's folder (O_CREAT |
O_EXCL, so never a file or symlink someone put there), written, given its mode, fsync'd,
then `os.replace`d over the target. A reader sees the old file or the new one, never half
of one; a symlink at the target is replaced, never written through.

`Staged`: the same for files a writer opens by name (python-can's `can.Logger`, pyarrow,
a CSV stream): each written under its own name in a new hidden folder beside its target,
then all fsync'd and renamed into place; nothing left if not.

`read_regular`: the file opened without blocking (a FIFO does not hang the caller), checked
with fstat on that open file (no race between a check and the open) to be a regular file,
and read up to a size cap (a file that grows while it is read is refused too).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import stat
import tempfile
from collections.abc import Iterable, Iterator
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
    except BaseException as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        if isinstance(exc, OSError) and (named := named_error(exc, path)) is not exc:
            raise named from exc
        raise
    _fsync_folder(path.parent)


def private_dir(path: str | Path) -> Path:
    """`path` as a folder of this user's alone: made with mode 0700 if missing (its parent
    must exist); UnsafeFile if it is a symlink, not a folder, someone else's, or open to
    others (a folder in a shared /tmp that someone else made first)."""
    path = Path(path)
    with contextlib.suppress(FileExistsError):
        path.mkdir(mode=0o700)
    st = os.lstat(path)
    if not stat.S_ISDIR(st.st_mode):
        kind = "a symlink" if stat.S_ISLNK(st.st_mode) else "not a folder"
        raise UnsafeFile(f"{path}: {kind}, not this user's own folder")
    if st.st_uid != os.getuid() or st.st_mode & 0o077:
        raise UnsafeFile(
            f"{path}: not this user's own folder (owner uid {st.st_uid}, mode "
            f"{stat.S_IMODE(st.st_mode):o}; want uid {os.getuid()}, 700)"
        )
    return path


def named_error(exc: OSError, path: str | Path) -> OSError:
    """`exc`, or, if it names no file, the same error naming `path`: a full disk or
    `ulimit -f` fails a write without a name (`[Errno 27] File too large`), and so do
    writers such as pyarrow's; the target's name is the one a user can act on."""
    if exc.filename is not None:
        return exc
    return OSError(exc.errno, exc.strerror or str(exc), str(path))


@contextlib.contextmanager
def naming(path: str | Path) -> Iterator[None]:
    """Writes to `path` in the block: an OSError naming no file is raised naming it."""
    try:
        yield
    except OSError as exc:
        named = named_error(exc, path)
        if named is exc:
            raise
        raise named from exc


class Staged:
    """Files written by name in a temporary folder, renamed into place by `commit`.

        with Staged() as staged:
            write(staged.path(out / "a.csv")); write(staged.path(out / "b.log.gz"))
            staged.commit()   # fsync'd, then renamed in the order asked for

    Each target's file is written under its own name in a new hidden folder beside it
    (`mkdtemp`: `out/.tmp-k3j9x2ab/b.log.gz`, mode 0700, so no one else can plant a file
    or a link in it): a writer that chooses the format by the suffixes (`can.Logger`) or
    records the name (gzip's header) sees the target's. The rename out of it stays on
    the target's file system, so it is atomic. Leaving the block without `commit` (an
    exception, an interrupt) removes the temporary folders; the targets keep what they
    held.
    """

    def __init__(self, mode: int = 0o644) -> None:
        self.mode = mode
        self._files: dict[Path, Path] = {}
        self._folders: dict[Path, Path] = {}

    def path(self, final: Path) -> Path:
        """The temporary path to write `final` under (made, empty, O_EXCL)."""
        tmp = self._files.get(final)
        if tmp is None:
            folder = self._folders.get(final.parent)
            if folder is None:
                folder = Path(tempfile.mkdtemp(prefix=".tmp-", dir=final.parent))
                self._folders[final.parent] = folder
            tmp = folder / final.name
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, self.mode)
            try:
                os.fchmod(fd, self.mode)  # explicit: not the umask's
            finally:
                os.close(fd)
            self._files[final] = tmp
        return tmp

    def commit(self, first_removed: Iterable[Path] = ()) -> None:
        """Remove `first_removed` (a mark of a whole set, so that none stands beside a
        mixed one while the files are renamed), then fsync and rename every file."""
        for tmp in self._files.values():
            fd = os.open(tmp, os.O_RDONLY | os.O_CLOEXEC)
            try:
                os.fsync(fd)  # on disk before a name (and then an entry) says it is there
            finally:
                os.close(fd)
        for path in first_removed:
            path.unlink(missing_ok=True)
        while self._files:
            final, tmp = next(iter(self._files.items()))
            os.replace(tmp, final)
            del self._files[final]
        for parent in self._folders:
            _fsync_folder(parent)
        self.discard()

    def discard(self) -> None:
        """Remove the temporary folders and what is left in them."""
        for folder in self._folders.values():
            shutil.rmtree(folder, ignore_errors=True)
        self._files.clear()
        self._folders.clear()

    def __enter__(self) -> Staged:
        return self

    def __exit__(self, *exc: object) -> None:
        self.discard()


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
