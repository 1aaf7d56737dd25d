"""The command line: bad arguments and bad files end with status 2 and one clear line.

No traceback for anything a user can type; an unwritable output is found before the
work, not after it.
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest

from rollcan.cli import main

ROOT = Path(__file__).parents[1]


@pytest.mark.parametrize(
    "argv",
    [
        ["evaluate", "run", "truth.csv", "--skip", "-5"],
        ["evaluate", "run", "truth.csv", "--skip", "nan"],
        ["monitor", "--duration", "0"],
    ],
)
def test_values_that_cannot_work_are_usage_errors(argv, capsys) -> None:
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2
    assert "must be a number" in capsys.readouterr().err


def test_an_unknown_demo_scenario_is_refused(tmp_path, capsys) -> None:
    assert main(["demo", "--scenario", "nosuch", "-o", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "--scenario 'nosuch': no such scenario; known: " in err and "fishhook" in err


def _bad_outputs(tmp_path: Path) -> list[tuple[str, str]]:
    existing = tmp_path / "a-file"
    existing.write_text("x")
    return [
        (str(existing), "exists and is not a directory"),
        ("/dev/null", "exists and is not a directory"),
        ("/proc/rollcan-nope", "cannot make the directory"),
        ("/dev/null/below", "cannot make the directory"),
    ]


@pytest.mark.parametrize("command", ["replay", "simulate", "demo"])
def test_an_output_directory_that_cannot_be_one_is_refused(tmp_path, capsys, command) -> None:
    log = tmp_path / "drive.log"
    log.write_text("(1.000000) can0 0C2#0102030405060708\n")
    for output, expected in _bad_outputs(tmp_path):
        argv = {
            "replay": ["replay", str(log), "-o", output],
            "simulate": ["simulate", "straight", "-o", output],
            "demo": ["demo", "-o", output],
        }[command]
        assert main(argv) == 2, output
        err = capsys.readouterr().err
        assert f"-o {output}: {expected}" in err and "Traceback" not in err


def test_calibrate_checks_its_output_file_before_the_fit(tmp_path, capsys) -> None:
    log = tmp_path / "drive.log"
    log.write_text("(1.000000) can0 0C2#0102030405060708\n")
    for output, expected in [
        (str(tmp_path), "is a directory, not a file"),
        ("/proc/rollcan-nope/vehicle.toml", "no such directory"),
        ("/nonexistent-dir/vehicle.toml", "no such directory"),
    ]:
        start = time.monotonic()
        assert main(["calibrate", str(log), "-o", output]) == 2
        assert time.monotonic() - start < 5.0  # no fit ran
        assert f"-o {output}: {expected}" in capsys.readouterr().err


def test_a_closed_pipe_ends_quietly() -> None:
    """`rollcan check-config | head -1`: the reader goes away before rollcan writes."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "rollcan", "check-config"],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    proc.stdout.close()  # nobody reads: rollcan's writes hit a broken pipe
    _, err = proc.communicate(timeout=60)
    assert b"Traceback" not in err and b"BrokenPipe" not in err, err
    assert proc.returncode == 141


def test_check_config_into_head_prints_no_traceback() -> None:
    proc = subprocess.run(
        f"{sys.executable} -m rollcan check-config | head -1",
        shell=True,
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.stdout.startswith("config") and "Traceback" not in proc.stderr


# --- evaluate: the inputs must be a replay and the truth of the same drive ----------------


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, Path]:
    scenarios = pytest.importorskip("rollcan.sim.scenarios", reason="needs rollcan[sim]")
    folder = tmp_path_factory.mktemp("runs")
    made = {}
    for name in ("fishhook", "dlc"):
        files = scenarios.generate(name, folder, seed=2)
        assert main(["replay", str(files.log), "-o", str(folder / name)]) == 0
        made[name] = folder / name
        made[f"{name}-truth"] = files.truth
    return made


def test_evaluate_refuses_inputs_that_are_not_a_run_and_its_truth(runs, tmp_path, capsys):
    header_only = tmp_path / "header.truth.csv"
    header_only.write_text(runs["fishhook-truth"].read_text().splitlines()[0] + "\n")
    run, truth = str(runs["fishhook"]), str(runs["fishhook-truth"])
    cases = [
        ([run, "/dev/null"], "/dev/null: empty, no header row"),
        ([run, str(header_only)], "no data rows (header only?)"),
        ([run, str(runs["fishhook"] / "estimates.csv")], "not a truth CSV of `rollcan simulate`"),
        (
            [run, str(runs["dlc-truth"])],
            (
                "is not a replay of the drive in",
                "too little overlap",
                "is the truth of dlc",
                "is the truth of fishhook",
            ),
        ),
        (
            [str(runs["dlc"]), truth],
            (
                "is not a replay of the drive in",
                "too little overlap",
                "is the truth of dlc",
                "is the truth of fishhook",
            ),
        ),
        ([str(tmp_path), truth], "estimates.csv"),
    ]
    for args, expected in cases:
        assert main(["evaluate", *args]) == 2, args
        err = capsys.readouterr().err
        expected = (expected,) if isinstance(expected, str) else expected
        assert any(e in err for e in expected) and "Traceback" not in err, err
    assert main(["evaluate", run, truth]) == 0  # the right pair still works
