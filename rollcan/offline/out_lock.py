"""One replay run per output directory at a time: OUT/.rollcan-replay.lock.

The lock file names its holder (`pid`, `host`, `since`) and is held with flock(2) for the
run. A second run on the same OUT finds the flock taken and refuses, naming the holder
(`LockedError`). A run killed without removing its lock (SIGKILL, a power cut) leaves the
file but not the flock: the next run on the same host checks that the pid named is not
running and takes the lock over with a warning. A lock naming another host, or a pid
that is running, is never taken over: its holder may be writing over a shared file
system whose flock does not reach this host.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import logging
import os
import socket
import time
from collections.abc import Iterator
from pathlib import Path

LOCK_FILE = ".rollcan-replay.lock"

log = logging.getLogger(__name__)


class LockedError(Exception):
    """Another run holds the output directory."""


def _holder(text: str) -> dict:
    try:
        holder = json.loads(text)
    except ValueError:
        return {}
    return holder if isinstance(holder, dict) else {}


def _describe(holder: dict) -> str:
    if not holder:
        return "a run that left no name"
    return f"pid {holder.get('pid')} on {holder.get('host')} (since {holder.get('since')})"


def _running(pid: object) -> bool:
    if not isinstance(pid, int) or pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process: running
        return True
    return True


def _open_locked(path: Path) -> int:
    """The lock file's descriptor, flock'ed; LockedError if another run holds it."""
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _holder(os.read(fd, 4096).decode("utf-8", "replace"))
            os.close(fd)
            raise LockedError(
                f"{path.parent}: another replay is writing there: {_describe(holder)}; "
                f"wait for it to end, or give another output directory ({path})"
            ) from None
        try:
            same = os.stat(path).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            return fd
        # The holder removed the file between our open and our flock: the flock is on
        # a file no other run will see; try again on the path's file.
        os.close(fd)


@contextlib.contextmanager
def out_lock(out: Path) -> Iterator[Path]:
    """Hold OUT's lock for the block (see the module docstring); yields the lock's path."""
    path = out / LOCK_FILE
    fd = _open_locked(path)
    try:
        old = os.read(fd, 4096).decode("utf-8", "replace")
        if old.strip():
            holder = _holder(old)
            host = socket.gethostname()
            if holder.get("host") != host or _running(holder.get("pid")):
                raise LockedError(
                    f"{out}: a lock names {_describe(holder)}, which this run cannot tell "
                    f"ended; if no replay is writing there, remove {path}"
                )
            log.warning(
                "%s: taking over the lock of %s, which is not running", out, _describe(holder)
            )
        me = {
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "since": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        }
        os.ftruncate(fd, 0)
        os.pwrite(fd, (json.dumps(me) + "\n").encode(), 0)
        try:
            yield path
        finally:
            path.unlink(missing_ok=True)  # before the flock goes: see _open_locked
    finally:
        os.close(fd)
