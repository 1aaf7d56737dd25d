"""The command line's exit statuses: README.md's table is rollcan.cli.errors.Exit; a user's
error is one line and status 2, a bug one line saying so and status 1 (a ValueError too);
only the subcommand that runs is imported."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from rollcan.cli import COMMANDS, _command, build_parser, main
from rollcan.cli.errors import Exit, RollcanError, user_errors
from rollcan.vehicle import ConfigError

ROOT = Path(__file__).parents[1]


def _readme_statuses() -> dict[int, str]:
    """The exit-status table of README.md: status -> meaning."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    section = text.split("### Exit status", 1)[1].split("\n#", 1)[0]
    rows = re.findall(r"^\| (\d+) \| (.+) \|$", section, flags=re.MULTILINE)
    return {int(status): meaning for status, meaning in rows}


def test_the_readme_table_lists_every_exit_status() -> None:
    assert sorted(_readme_statuses()) == sorted(e.value for e in Exit)


def _fail_config_load(monkeypatch, exc: Exception) -> None:
    def load_config(path):
        raise exc

    monkeypatch.setattr("rollcan.gateway.config.load_config", load_config)


@pytest.mark.parametrize("exc", [ValueError("boom"), KeyError("boom"), ZeroDivisionError()])
def test_an_exception_nothing_expected_is_a_bug_in_one_line(monkeypatch, capsys, exc) -> None:
    _fail_config_load(monkeypatch, exc)
    assert main(["check-config"]) == Exit.INTERNAL == 1
    err = capsys.readouterr().err
    assert err.startswith("error: internal error in rollcan check-config, a bug: ")
    assert err.count("\n") == 1 and "Traceback" not in err


def test_a_config_error_is_the_users_in_one_line(monkeypatch, capsys) -> None:
    _fail_config_load(monkeypatch, ConfigError("rollcan.toml: [bus] bitrate = -1: must be > 0"))
    assert main(["check-config"]) == Exit.USER == 2
    assert capsys.readouterr().err == "error: rollcan.toml: [bus] bitrate = -1: must be > 0\n"


def test_vv_shows_the_traceback_of_a_bug() -> None:
    """In a process of its own: logging is configured by main() there, not by pytest."""
    code = (
        "import sys\nimport rollcan.gateway.config as c\nfrom rollcan.cli import main\n"
        "def load_config(path):\n    raise ValueError('boom')\n"
        "c.load_config = load_config\nsys.exit(main(sys.argv[1:]))"
    )
    for flags, traceback in (["-vv"], True), (["-v"], False), ([], False):
        done = subprocess.run(
            [sys.executable, "-c", code, *flags, "check-config"], capture_output=True, text=True
        )
        assert done.returncode == 1
        assert ("Traceback" in done.stderr) is traceback, done.stderr
        last = done.stderr.rstrip().splitlines()[-1]
        assert last.startswith("error: internal error in rollcan check-config, a bug: ValueError")


def test_an_os_error_is_one_line_status_2(monkeypatch, tmp_path, capsys) -> None:
    """The system refused a file (a full disk here): the user's to fix, not a bug."""

    def write_atomic(path, data, mode=0o644):
        raise OSError(28, "No space left on device", str(path))

    monkeypatch.setattr("rollcan.files.write_atomic", write_atomic)
    spec = ROOT / "rollcan" / "data" / "vehicles"
    spec = next(spec.glob("*.spec.toml"))
    out = tmp_path / "vehicle.toml"
    assert main(["vehicle-from-spec", str(spec), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert err == f"error: [Errno 28] No space left on device: '{out}'\n"


def test_user_errors_maps_the_kinds_named_and_no_other() -> None:
    with pytest.raises(RollcanError, match=r"^bad key$"), user_errors(ConfigError):
        raise ConfigError("bad key")
    with pytest.raises(ValueError, match=r"^a bug$"), user_errors(ConfigError):
        raise ValueError("a bug")  # ConfigError's base class is not mapped


def test_a_negative_load_is_refused_by_the_parser(capsys) -> None:
    with pytest.raises(SystemExit) as info:
        main(["simulate", "straight", "--load", "-5", "1"])
    assert info.value.code == 2
    assert "must be a number >= 0" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("argv", "command"),
    [
        (["status"], "status"),
        (["-v", "replay", "x.log", "-o", "out"], "replay"),
        (["-qq", "--verbose", "monitor"], "monitor"),
        (["--help"], None),
        (["-h", "status"], None),  # the full help: every subcommand
        (["--version"], None),
        (["nosuch"], None),
        ([], None),
    ],
)
def test_the_subcommand_is_found_before_parsing(argv, command) -> None:
    assert _command(argv) == command


def test_the_parser_of_one_subcommand_parses_as_the_full_one() -> None:
    argv = ["-v", "replay", "a.log", "b.log", "-o", "out", "--workers", "2"]
    assert vars(build_parser("replay").parse_args(argv)) == vars(build_parser().parse_args(argv))


def test_only_the_subcommand_that_runs_is_imported(tmp_path) -> None:
    code = (
        "import sys\nfrom rollcan.cli import main\n"
        f"status = main(['status', {str(tmp_path / 'none.json')!r}])\n"
        "print(status, sorted(m for m in sys.modules if m.startswith('rollcan.cli.')))"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.stdout.split(" ", 1) == ["2", "['rollcan.cli.errors', 'rollcan.cli.status']\n"]


def test_the_full_help_names_every_subcommand() -> None:
    text = build_parser().format_help()
    assert all(f"    {name}" in text for name in COMMANDS)
