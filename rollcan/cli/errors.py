"""How a command ends: its exit status (the README's table), and the errors a user can fix.

A `RollcanError` is said in one line on stderr, `error: ...`, with no traceback (with -vv
in the debug log), and ends the command with status 2. The library's own exceptions for
what a user gave (a config, a log, an output) are mapped to it where the command calls
the library (`user_errors`), never by their base class: anything else, a ValueError or a
KeyError too, is a bug, said as one (`internal_error`), status 1.
"""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Iterator
from enum import IntEnum


class Exit(IntEnum):
    """The exit statuses of `rollcan`."""

    OK = 0
    INTERNAL = 1
    """A bug in rollcan: an exception nothing expected."""
    USER = 2
    """A RollcanError: an argument, a file, a config or the system refused what was asked."""
    NOT_RUNNING = 3
    """`status`: the daemon of the stats file is not running, or the file is not current."""
    INTERRUPTED = 130
    """SIGINT (^C), as a shell reports it."""
    BROKEN_PIPE = 141
    """stdout closed by its reader (`rollcan check-config | head`), as a shell reports it."""


class RollcanError(Exception):
    """Something the user can fix, said in one line: exit status 2."""

    status: int = Exit.USER


class UsageError(RollcanError):
    """A command-line value, or a combination of them, that cannot work."""


class MissingExtra(RollcanError):
    """An optional dependency the command needs is not installed; names the extra."""


EXTRAS = {"vehiclemodels": "sim", "matplotlib": "plots", "pyarrow": "fleet"}
"""Top-level module of an optional dependency -> the extra that installs it."""


@contextlib.contextmanager
def user_errors(*kinds: type[Exception]) -> Iterator[None]:
    """`with user_errors(ConfigError, LogError): ...`: those exceptions, raised in the block,
    raised again as RollcanError with their message (what a user gave that cannot work)."""
    try:
        yield
    except kinds as exc:
        raise RollcanError(str(exc)) from exc


def as_user_error(exc: Exception, command: str) -> RollcanError | None:
    """`exc` as the user's error, or None for a bug: a RollcanError, a missing extra, or an
    OSError (the system refused a file, a folder or a device: missing, no permission, a full
    disk; its message names it)."""
    if isinstance(exc, RollcanError):
        return exc
    if isinstance(exc, ModuleNotFoundError):
        extra = EXTRAS.get((exc.name or "").partition(".")[0])
        if extra is None:
            return None
        return MissingExtra(
            f'rollcan {command} needs the {extra!r} extra: pip install "rollcan[{extra}]"'
        )
    if isinstance(exc, OSError):
        return RollcanError(str(exc))
    return None


def internal_error(command: str, exc: BaseException) -> int:
    """Exit status 1 for an unexpected exception: one line saying it is a bug, the traceback
    in the debug log (-vv), or in the log at once for the daemon, whose log is what an
    operator reads."""
    import logging

    logger = logging.getLogger("rollcan")
    if command == "run":
        logger.error("rollcan run failed", exc_info=exc)
    else:
        logger.debug("rollcan %s failed", command, exc_info=exc)
    print(
        f"error: internal error in rollcan {command}, a bug: {type(exc).__name__}: {exc} "
        "(rollcan -vv shows the traceback)",
        file=sys.stderr,
    )
    return Exit.INTERNAL
