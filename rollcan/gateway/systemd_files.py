"""`rollcan systemd-install`: the unit, the networkd files and a config, written under a root.

The files are the ones rollcan ships (`systemd/` in the repository, `rollcan/data/systemd/`
in the wheel). The unit's ExecStart is pointed at the rollcan being run, so a venv
anywhere works; the networkd files and the config are the user's once written (bit rate,
channel, mapping), so an existing one is kept unless `force`. Nothing here runs systemctl:
the caller prints the commands, and a test can install into a temporary folder. Each file
is written by `rollcan.files.write_atomic`: a new temporary file, then rename, so a symlink
planted at the target or at a temporary name is replaced or ignored, never written through.
"""

from __future__ import annotations

import os
import shlex
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

from rollcan.files import read_regular, write_atomic
from rollcan.resources import data_path

UNIT_EXEC = "/opt/rollcan/venv/bin/rollcan"
"""The rollcan path in the shipped unit's ExecStart, replaced by the installed one."""

CONFIG_PATH = "etc/rollcan/rollcan.toml"
_MAX_BYTES = 1 << 20
"""An installed file larger than this is not one of rollcan's (they are a few kB)."""


@dataclass(frozen=True, slots=True)
class Written:
    """One file of the install: where it went and what was done ("wrote", "kept", "same")."""

    path: Path
    action: str


def rollcan_command() -> str:
    """How systemd should start this rollcan: its console script, else `python -m rollcan`."""
    script = Path(sys.executable).with_name("rollcan")
    if script.is_file() and os.access(script, os.X_OK):
        return shlex.quote(str(script))
    return f"{shlex.quote(sys.executable)} -m rollcan"


def unit_text(command: str) -> str:
    """The shipped rollcan.service with ExecStart running `command`."""
    text = data_path("systemd/rollcan.service").read_text()
    if UNIT_EXEC not in text:
        raise ValueError(f"the shipped unit has no {UNIT_EXEC} in ExecStart")
    return text.replace(UNIT_EXEC, command)


def config_text(vcan: bool) -> str:
    """The shipped /etc/rollcan/rollcan.toml; on vcan0 for a bench if `vcan`."""
    text = data_path("systemd/rollcan.toml").read_text()
    if vcan:
        line = 'channel = "can0"'
        if line not in text:
            raise ValueError(f"the shipped config has no {line!r} line")
        text = text.replace(line, 'channel = "vcan0"')
    return text


def planned_files(command: str, vcan: bool) -> dict[str, tuple[str, bool]]:
    """Path under the root -> (contents, replace if present)."""
    networks = ("80-vcan0.netdev", "80-vcan0.network") if vcan else ("80-can0.network",)
    files = {"etc/systemd/system/rollcan.service": (unit_text(command), True)}
    for name in networks:
        files[f"etc/systemd/network/{name}"] = (data_path(f"systemd/{name}").read_text(), False)
    files[CONFIG_PATH] = (config_text(vcan), False)
    return files


def install(
    root: str | Path = "/",
    *,
    vcan: bool = False,
    force: bool = False,
    command: str | None = None,
) -> list[Written]:
    """Write the files under `root`; the unit is always replaced, the others only if `force`."""
    root = Path(root)
    done = []
    for relative, (text, replace) in planned_files(command or rollcan_command(), vcan).items():
        path = root / relative
        if os.path.lexists(path):
            if _current_text(path) == text:
                done.append(Written(path, "same"))
                continue
            if not (replace or force):
                done.append(Written(path, "kept"))
                continue
        path.parent.mkdir(parents=True, exist_ok=True, mode=0o755)
        # 0644: systemd and networkd read them as root, the operator as anyone.
        write_atomic(path, text, 0o644)
        done.append(Written(path, "wrote"))
    return done


HIDDEN = (
    ("ProtectHome=yes hides /home, /root and /run/user from it", ("/home", "/root", "/run/user")),
    (
        "PrivateTmp=yes gives it its own empty /tmp and /var/tmp (and the system cleans "
        "temporary folders)",
        ("/tmp", "/var/tmp"),
    ),
)
"""What the shipped unit hides from the service: (why, the folders)."""


def hidden_warnings(command: str, package: Path | None = None) -> list[str]:
    """A warning line for each of the unit's rules (`HIDDEN`, and the temporary folder,
    tempfile.gettempdir()) that hides the executable of `command` or the rollcan package
    (`package`, default: the one running) from the service."""
    if package is None:
        package = Path(__file__).resolve().parents[1]
    words = shlex.split(command)
    places = {"runs": Path(words[0]) if words else Path(command), "imports rollcan from": package}
    (home, home_folders), (tmp, tmp_folders) = HIDDEN
    rules = [(home, home_folders), (tmp, (*tmp_folders, tempfile.gettempdir()))]
    lines = []
    for why, folders in rules:
        for verb, path in places.items():
            resolved = path.resolve()
            if any(resolved.is_relative_to(Path(f).resolve()) for f in folders):
                lines.append(
                    f"warning: the unit {verb} {path}, but {why}: install rollcan in a venv "
                    "elsewhere (e.g. /opt/rollcan/venv)"
                )
                break
    return lines


def _current_text(path: Path) -> str | None:
    """What an installed file holds, or None if it is not a regular file rollcan could
    have written (a symlink to one is read: systemd follows it too)."""
    try:
        return read_regular(path, _MAX_BYTES).decode()
    except (OSError, UnicodeDecodeError):
        return None


def report(done: list[Written], root: str | Path, command: str, package: Path | None = None) -> str:
    """What `install` did, a warning where the unit cannot reach `command` or the rollcan
    package (`package`, default: this one) it imports, then the commands that enable the
    service."""
    lines = []
    for w in done:
        note = {
            "wrote": "",
            "same": " (unchanged)",
            "kept": " (kept: it exists and differs; --force replaces it)",
        }[w.action]
        lines.append(f"{w.action:5s} {w.path}{note}")
    lines += hidden_warnings(command, package)
    config = Path("/") / CONFIG_PATH
    if Path(root).resolve() == Path("/"):
        lines += [
            "next:",
            f"  {command} check-config {config}",
            "  systemctl daemon-reload && systemctl enable --now systemd-networkd rollcan",
            f"  {command} status     # the running daemon's /run/rollcan/stats.json",
        ]
    else:
        lines.append(f"files under {root}; on the target: systemctl daemon-reload, then enable")
    return "\n".join(lines)
