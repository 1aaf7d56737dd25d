"""-v info, -vv debug, -q quieter: the same for every command, but for the daemon's info."""

from __future__ import annotations

import logging
import subprocess
import sys
from pathlib import Path

import pytest

from rollcan.cli import build_parser, log_level

ROOT = Path(__file__).parents[1]


@pytest.mark.parametrize(
    ("argv", "level"),
    [
        (["replay", "x.log", "-o", "out"], logging.WARNING),
        (["-v", "replay", "x.log", "-o", "out"], logging.INFO),
        (["-vv", "replay", "x.log", "-o", "out"], logging.DEBUG),
        (["-v", "-v", "-v", "replay", "x.log", "-o", "out"], logging.DEBUG),
        (["-q", "replay", "x.log", "-o", "out"], logging.ERROR),
        (["-qq", "replay", "x.log", "-o", "out"], logging.ERROR),
        (["run"], logging.INFO),  # the daemon's health lines are its journal
        (["-v", "run"], logging.INFO),
        (["-vv", "run"], logging.DEBUG),
        (["-q", "run"], logging.WARNING),
        (["-qq", "run"], logging.ERROR),
    ],
)
def test_log_level(argv: list[str], level: int) -> None:
    args = build_parser().parse_args(argv)
    assert log_level(args.command, args.verbose, args.quiet) == level


def test_verbose_and_quiet_together_are_refused(capsys) -> None:
    with pytest.raises(SystemExit) as info:
        build_parser().parse_args(["-v", "-q", "status"])
    assert info.value.code == 2
    assert "not allowed with" in capsys.readouterr().err


def test_help_says_what_v_and_vv_do() -> None:
    text = build_parser().format_help()
    assert "-v: info log, -vv: debug log" in " ".join(text.split())


def test_errors_are_said_at_every_level(tmp_path) -> None:
    """A command that fails says so in one line, -q or not."""
    missing = tmp_path / "none.json"

    def run(*flags: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [sys.executable, "-m", "rollcan", *flags, "status", str(missing)],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=60,
        )

    plain, quiet = run(), run("-q")
    assert plain.returncode == quiet.returncode == 2
    assert plain.stderr.startswith("error: no stats file")
    assert quiet.stderr == plain.stderr  # errors are said at any level
