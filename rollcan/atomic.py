"""Files that appear whole or not at all: written under a temporary name in their own
folder, renamed into place when complete.

A rename within one folder is atomic (POSIX rename(2)): a reader sees the old file or
the new one, never a part, and a run that fails or is interrupted leaves no empty or
partial file under the final name (its temporary file is removed). The temporary name
keeps the final name's suffixes and adds none (`.tmp-<pid>-<random>-output.log.gz`):
python-can's `can.Logger` chooses the format by them; the leading dot keeps it out of
directory scans.

`rollcan.gateway.stats.write_atomic` and `rollcan.gateway.adapted_state.save_state` do
the same for the daemon's files (to be merged with this module).
"""

from __future__ import annotations

import os
import secrets
from collections.abc import Iterable
from pathlib import Path
from types import TracebackType


def temporary_beside(path: Path) -> Path:
    """A fresh temporary name in `path`'s folder that ends like `path`."""
    return path.with_name(f".tmp-{os.getpid()}-{secrets.token_hex(4)}-{path.name}")


def is_temporary(name: str) -> bool:
    """True for a name `temporary_beside` makes."""
    return name.startswith(".tmp-")


def write_text_atomic(path: Path, text: str) -> None:
    """Replace `path` with `text`, whole or not at all; an OSError names `path`."""
    tmp = temporary_beside(path)
    try:
        with tmp.open("w", encoding="utf-8") as f:
            f.write(text)
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        if exc.filename is not None:
            raise
        # A full disk or `ulimit -f` fails a write with no file name: give the final one.
        raise OSError(exc.errno, exc.strerror or str(exc), str(path)) from exc
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


class Staged:
    """Several files written under temporary names, renamed into place by `commit`.

        with Staged() as staged:
            write(staged.path(out / "a.csv")); write(staged.path(out / "b.log"))
            staged.commit()       # renamed in the order their paths were asked for

    Leaving the block without `commit` (an exception, an interrupt) removes every
    temporary file; the final names keep what they held before.
    """

    def __init__(self) -> None:
        self._files: dict[Path, Path] = {}

    def path(self, final: Path) -> Path:
        """The temporary path to write `final` under."""
        tmp = self._files.get(final)
        if tmp is None:
            tmp = self._files[final] = temporary_beside(final)
        return tmp

    def commit(self, first_removed: Iterable[Path] = ()) -> None:
        """Remove `first_removed` (a completion marker, so that no reader takes a mixed
        set for a whole one while the files are renamed), then rename every file."""
        for path in first_removed:
            path.unlink(missing_ok=True)
        while self._files:
            final, tmp = next(iter(self._files.items()))
            os.replace(tmp, final)
            del self._files[final]

    def discard(self) -> None:
        """Remove the temporary files not renamed."""
        for tmp in self._files.values():
            tmp.unlink(missing_ok=True)
        self._files.clear()

    def __enter__(self) -> Staged:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.discard()
