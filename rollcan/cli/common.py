"""What the subcommands share: argument types, the bus arguments, output checks."""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from rollcan.cli.errors import UsageError

TYPE_CHECKING = False  # typing.TYPE_CHECKING without importing typing for `rollcan --help`
if TYPE_CHECKING:
    from typing import Any


def non_negative(text: str) -> float:
    """An argparse type: a finite number >= 0."""
    value = float(text)
    if not (value >= 0 and value != float("inf")):
        raise argparse.ArgumentTypeError(f"{text!r}: must be a number >= 0")
    return value


def positive(text: str) -> float:
    """An argparse type: a finite number > 0."""
    value = float(text)
    if not (value > 0 and value != float("inf")):
        raise argparse.ArgumentTypeError(f"{text!r}: must be a number > 0")
    return value


def positive_int(text: str) -> int:
    """An argparse type: a whole number > 0."""
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value <= 0:
        raise argparse.ArgumentTypeError(f"{text!r}: must be a whole number > 0")
    return value


def add_config_argument(p: argparse.ArgumentParser) -> None:
    """--config FILE: the gateway config a subcommand runs with."""
    p.add_argument("--config", metavar="FILE", help="gateway TOML (default: built-in defaults)")


def add_bus_arguments(p: argparse.ArgumentParser) -> None:
    """--interface, --channel and --bitrate: the [bus] table's values, replaced.

    After python-can's `can.cli.add_bus_arguments`, which does not fit: it adds -i/-c/-b
    and CAN FD, timing and bus-kwargs options the config's [bus] table holds, restricts
    --interface to python-can's names (the config check refuses an unknown one with the
    file and key), gives no defaults in its help and imports python-can to build the
    parser. `bus_overrides` reads them back.
    """
    p.add_argument(
        "--interface",
        help="python-can interface, overrides [bus] interface (default: the config's, else "
        "python-can's own configuration, else udp_multicast on this host)",
    )
    p.add_argument(
        "--channel",
        help="bus channel, overrides [bus] channel (default: the config's, else the "
        "interface's: 239.74.163.2 for udp_multicast, rollcan for the others)",
    )
    p.add_argument(
        "--bitrate",
        type=int,
        help="bit rate, bit/s, overrides [bus] bitrate (default: the config's, else the "
        "interface's own)",
    )


def bus_overrides(args: argparse.Namespace) -> dict[str, Any]:
    """The bus arguments of `add_bus_arguments`, as `with_bus` and `daemon.run` take them."""
    return {"interface": args.interface, "channel": args.channel, "bitrate": args.bitrate}


def output_dir(path: str) -> Path:
    """`-o DIR`, made if missing; UsageError if it is a file, or cannot be made or written."""
    folder = Path(path)
    if folder.exists() and not folder.is_dir():
        raise UsageError(f"-o {path}: exists and is not a directory")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"-o {path}: cannot make the directory: {exc.strerror or exc}") from None
    if not os.access(folder, os.W_OK | os.X_OK):
        raise UsageError(f"-o {path}: the directory is not writable")
    return folder


def output_file(path: str) -> Path:
    """`-o FILE`, checked before any work: its folder must exist and be writable."""
    file = Path(path)
    if file.is_dir():
        raise UsageError(f"-o {path}: is a directory, not a file")
    parent = file.parent
    if not parent.is_dir():
        raise UsageError(f"-o {path}: no such directory {parent}")
    if not os.access(parent, os.W_OK | os.X_OK) or (file.exists() and not os.access(file, os.W_OK)):
        raise UsageError(f"-o {path}: not writable")
    return file


def fields(result: object) -> dict[str, Any]:
    """A result dataclass's fields, as `jsonable` writes them."""
    from rollcan.jsonable import jsonable

    found = jsonable(result)
    assert isinstance(found, dict)
    return found
