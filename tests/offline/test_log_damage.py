"""Damaged, empty, unknown and strangely timed logs: `rollcan replay` says what happened.

Every format rollcan claims, written by python-can, then cut short, corrupted or emptied:
replay processes the valid part, writes its outputs and a summary.json that says where
the damage is and how much was lost, and the command line names the file and the
position. A log with nothing to replay is refused up front with exit status 2.
"""

from __future__ import annotations

import csv
import gzip
import itertools
import json
import random
from pathlib import Path

import can
import pytest

from rollcan.cli import main
from rollcan.gateway.config import default_config
from rollcan.offline.logfile import LogError
from rollcan.offline.replay import replay
from tests.gateway.scenario import left_turn, synthesise

FORMATS = [".log", ".asc", ".blf", ".csv", ".trc", ".log.gz", ".asc.gz", ".csv.gz", ".trc.gz"]
SECONDS = 3.0


@pytest.fixture(scope="module")
def drive() -> list[can.Message]:
    """A 3 s left turn on the project DBC, every mapped message at its period."""
    return synthesise(default_config(), left_turn, SECONDS, t0=1.0)


def _write(path: Path, frames: list[can.Message]) -> Path:
    # BLF in containers of 4 KiB (python-can's default 128 KiB would hold this short log
    # in one; a real log has many): a cut loses the container it falls in.
    options = {"max_container_size": 4096} if path.suffix == ".blf" else {}
    with can.Logger(path, **options) as writer:
        for msg in frames:
            writer.on_message_received(msg)
    return path


@pytest.fixture(scope="module")
def logs(drive, tmp_path_factory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("formats")
    made = {suffix: _write(folder / f"drive{suffix}", drive) for suffix in FORMATS}
    blf_gz = folder / "drive.blf.gz"  # python-can writes no .blf.gz; gzip writes it
    blf_gz.write_bytes(gzip.compress(made[".blf"].read_bytes()))
    made[".blf.gz"] = blf_gz
    return made


def _estimates(folder: Path) -> list[dict[str, str]]:
    with (folder / "estimates.csv").open() as f:
        return list(csv.DictReader(f))


@pytest.mark.parametrize("suffix", [*FORMATS, ".blf.gz"])
def test_a_whole_log_of_every_format_is_complete(logs, tmp_path, suffix) -> None:
    summary = replay(logs[suffix], tmp_path, progress=None).as_dict()
    assert summary["log_file"]["complete"] and summary["log_file"]["damage"] == []
    assert summary["frames_decoded"] == summary["frames_read"] > 1000
    assert summary["time"]["anomalies"] == []


def _cut(source: Path, target: Path, fraction: float) -> Path:
    """The first `fraction` of `source`, never right after a line end: a candump, CSV or
    TRC file cut exactly between two lines is a shorter log, which nothing can tell."""
    data = source.read_bytes()
    at = int(len(data) * fraction)
    if not source.name.endswith((".gz", ".blf")) and data[at - 1 : at] == b"\n":
        at += 1
    target.write_bytes(data[:at])
    return target


@pytest.mark.parametrize("suffix", [*FORMATS, ".blf.gz"])
@pytest.mark.parametrize("fraction", [0.5, 0.93, 0.9995])
def test_a_log_cut_short_is_replayed_to_its_cut_and_says_so(
    logs, tmp_path, capsys, suffix, fraction
) -> None:
    cut = _cut(logs[suffix], tmp_path / f"cut{suffix}", fraction)
    status = main(["replay", str(cut), "-o", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert status == 1, err  # written, but the log was damaged
    assert "Traceback" not in err
    assert f"{cut}:" in err and ("line " in err or "byte " in err)
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    report = summary["log_file"]
    assert not report["complete"] and report["damage"]
    assert all(d["position"] and d["what"] and d["lost"] for d in report["damage"])
    # The valid part was processed: estimates up to about where the file was cut.
    rows = _estimates(tmp_path / "out")
    covered = float(rows[-1]["t"]) - float(rows[0]["t"])  # (.asc and .blf start at 0)
    assert covered > SECONDS * fraction * 0.7 - 0.2
    assert summary["steps"] == len(rows) > 50


@pytest.mark.parametrize("suffix", [*FORMATS, ".blf.gz"])
def test_corrupted_bytes_anywhere_never_raise_past_the_boundary(logs, tmp_path, suffix) -> None:
    """Random bytes overwritten at random places: a report, or a refusal; never a crash."""
    rng = random.Random(hash(suffix) % 1000)
    data = bytearray(logs[suffix].read_bytes())
    for trial in range(6):
        damaged = bytearray(data)
        for _ in range(rng.choice([1, 5, 50])):
            at = rng.randrange(len(damaged))
            damaged[at : at + 4] = bytes(rng.randrange(256) for _ in range(4))
        path = tmp_path / f"bad{trial}{suffix}"
        path.write_bytes(bytes(damaged))
        try:
            summary = replay(path, tmp_path / f"out{trial}", progress=None).as_dict()
        except LogError as exc:
            assert str(path) in str(exc)
            continue
        c = summary
        rejected = sum(c["frames_rejected"].values())
        assert (
            c["frames_read"]
            == c["frames_decoded"] + c["frames_ignored"] + rejected + c["error_frames"]
        )


def test_one_bad_line_in_a_candump_log_costs_that_line_only(drive, tmp_path, capsys) -> None:
    lines = _write(tmp_path / "drive.log", drive).read_text().splitlines(keepends=True)
    middle = len(lines) // 2
    lines.insert(middle, "(200.5) can0 ZZZ#00\n")
    bad = tmp_path / "bad.log"
    bad.write_text("".join(lines))
    assert main(["replay", str(bad), "-o", str(tmp_path / "out")]) == 1
    err = capsys.readouterr().err
    assert f"{bad}: line {middle + 1}:" in err and "ZZZ" in err
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["frames_read"] == len(drive)  # every good line, before and after
    assert summary["frames_decoded"] == len(drive)
    (damage,) = summary["log_file"]["damage"]
    assert damage["position"] == f"line {middle + 1}" and damage["lost"] == "1 line"
    rows = _estimates(tmp_path / "out")
    assert float(rows[-1]["t"]) >= 1.0 + SECONDS - 0.02  # to the end of the log


def test_a_truncated_last_candump_line_is_named(drive, tmp_path, capsys) -> None:
    path = _write(tmp_path / "drive.log", drive)
    path.write_text(path.read_text() + "(5")
    assert main(["replay", str(path), "-o", str(tmp_path / "out")]) == 1
    err = capsys.readouterr().err
    assert f"{path}: line {len(drive) + 1}:" in err and "'(5'" in err


@pytest.mark.parametrize(
    ("name", "content", "expected"),
    [
        ("empty.log", b"", "empty log file (0 bytes)"),
        ("empty.blf", b"", "empty log file (0 bytes)"),
        ("empty.asc", b"", "empty log file (0 bytes)"),
        ("empty.log.gz", gzip.compress(b""), "nothing inside the gzip stream"),
        ("plain.log.gz", b"(1.0) can0 123#00\n", "not a gzip file"),
        ("cut.log.gz", gzip.compress(b"(1.0) can0 123#00\n" * 100)[:12], "no CAN frames"),
        ("garbage.asc", b"this is not\nan ASC file\n" * 20, "no CAN frames in it"),
        ("garbage.blf", b"LOGG" + bytes(200), "not a .blf file"),
        ("random.blf", bytes(range(256)) * 4, "not a .blf file"),
        ("fake.mf4", b"MDF     4.10    " + bytes(100), ".mf4"),
        ("drive.xyz", b"(1.0) can0 123#00\n", "unknown log format '.xyz'"),
        ("drive", b"(1.0) can0 123#00\n", "unknown log format"),
        ("drive.db", b"SQLite format 3\x00", "unknown log format '.db'"),
    ],
)
def test_logs_with_nothing_to_replay_are_refused_up_front(
    tmp_path, capsys, name, content, expected
) -> None:
    path = tmp_path / name
    path.write_bytes(content)
    out = tmp_path / "out"
    assert main(["replay", str(path), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert expected in err and str(path) in err and "Traceback" not in err
    assert not (out / "estimates.csv").exists()


def test_an_unreadable_log_is_refused(tmp_path, capsys) -> None:
    link = tmp_path / "mem.log"
    link.symlink_to("/proc/self/mem")  # reading it fails with EIO, even for root
    assert main(["replay", str(link), "-o", str(tmp_path / "out")]) == 2
    assert "cannot read" in capsys.readouterr().err
    folder = tmp_path / "folder.log"
    folder.mkdir()  # a directory is a fleet of the logs in it: here none
    assert main(["replay", str(folder), "-o", str(tmp_path / "out")]) == 2
    assert f"no logs to replay in {folder}" in capsys.readouterr().err


# --- the replay time rule, end to end -----------------------------------------------------


def _with_line(drive, tmp_path, change) -> Path:
    """The drive as a candump log with `change(lines)` applied."""
    lines = _write(tmp_path / "drive.log", drive).read_text().splitlines(keepends=True)
    change(lines)
    path = tmp_path / "changed.log"
    path.write_text("".join(lines))
    return path


def _stamp(line: str, t: float) -> str:
    return f"({t:.6f})" + line.split(")", 1)[1]


def test_an_epoch_stamp_amid_relative_time_does_not_step_through_the_gap(
    drive, tmp_path, capsys
) -> None:
    middle = len(drive) // 2

    def epoch(lines):
        lines[middle] = _stamp(lines[middle], 1_700_000_000.0)

    path = _with_line(drive, tmp_path, epoch)
    assert main(["replay", str(path), "-o", str(tmp_path / "out")]) == 0
    err = capsys.readouterr().err
    assert f"line {middle + 1}" in err and "outlier" in err
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["steps"] <= SECONDS * 100 + 2  # the log's 3 s, not 1.7e9 s
    (anomaly,) = summary["time"]["anomalies"]
    assert anomaly["kind"] == "outlier" and anomaly["position"] == f"line {middle + 1}"
    assert anomaly["frame"] == middle + 1 and anomaly["stamp"] == 1_700_000_000.0
    assert summary["frames_decoded"] == len(drive)
    assert (tmp_path / "out" / "estimates.csv").stat().st_size < 1_000_000


def test_a_line_stamped_600_s_ahead_loses_nothing(drive, tmp_path) -> None:
    middle = len(drive) // 2

    def ahead(lines):
        lines[middle] = _stamp(lines[middle], drive[middle].timestamp + 600.0)

    summary = replay(_with_line(drive, tmp_path, ahead), tmp_path / "out", progress=None)
    d = summary.as_dict()
    assert [a["kind"] for a in d["time"]["anomalies"]] == ["outlier"]
    rows = _estimates(tmp_path / "out")
    assert float(rows[-1]["t"]) >= 1.0 + SECONDS - 0.02  # the last 1.5 s were stepped
    assert d["steps"] <= SECONDS * 100 + 2
    assert "went_stale" in d and not d["went_stale"]  # no input went stale on the way


def test_the_clock_stepping_back_5_s_steps_every_second_of_driving(drive, tmp_path) -> None:
    middle = len(drive) // 2

    def back(lines):
        for i in range(middle, len(lines)):
            lines[i] = _stamp(lines[i], drive[i].timestamp - 5.0)

    summary = replay(_with_line(drive, tmp_path, back), tmp_path / "out", progress=None)
    d = summary.as_dict()
    (anomaly,) = d["time"]["anomalies"]
    assert anomaly["kind"] == "clock_back" and anomaly["frame"] == middle + 1
    assert d["time"]["replay_minus_log_time"] == pytest.approx(5.0, abs=0.02)
    assert d["steps"] >= SECONDS * 100 - 2  # all 3 s stepped, none lost to the step back
    assert not d["went_stale"]


def test_a_gap_longer_than_the_limit_restarts_and_is_reported(drive, tmp_path) -> None:
    middle = len(drive) // 2

    def gap(lines):
        for i in range(middle, len(lines)):
            lines[i] = _stamp(lines[i], drive[i].timestamp + 3600.0)

    summary = replay(_with_line(drive, tmp_path, gap), tmp_path / "out", progress=None)
    d = summary.as_dict()
    (anomaly,) = d["time"]["anomalies"]
    assert anomaly["kind"] == "gap" and anomaly["jump"] == pytest.approx(3600.0, abs=0.02)
    assert d["time"]["restarts"] == 1
    assert d["steps"] <= SECONDS * 100 + 3  # the hour is not stepped
    rows = _estimates(tmp_path / "out")
    times = [float(r["t"]) for r in rows]
    assert max(b - a for a, b in itertools.pairwise(times)) > 3599.0


def test_summary_json_is_strict_json_with_nan_stamps(drive, tmp_path) -> None:
    """A frame stamped NaN (a .csv can say so) is listed, and summary.json stays JSON."""
    frames = list(drive)
    frames[10] = can.Message(
        timestamp=float("nan"),
        arbitration_id=frames[10].arbitration_id,
        is_extended_id=frames[10].is_extended_id,
        data=frames[10].data,
    )
    summary = replay(_write(tmp_path / "nan.csv", frames), tmp_path / "out", progress=None)
    text = (tmp_path / "out" / "summary.json").read_text()
    json.loads(text, parse_constant=lambda c: pytest.fail(f"not strict JSON: {c}"))
    (anomaly,) = summary.as_dict()["time"]["anomalies"]
    assert anomaly["kind"] == "not_finite" and anomaly["position"] == "line 12"
