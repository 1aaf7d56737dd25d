"""rollcan's candump -L reader yields python-can LogReader's messages (functional, not timed)."""

from __future__ import annotations

import random
from pathlib import Path

import can
import pytest

from rollcan.gateway.candump import CandumpLog, open_log, read_candump

FIELDS = (
    "timestamp",
    "arbitration_id",
    "is_extended_id",
    "is_remote_frame",
    "is_error_frame",
    "is_fd",
    "is_rx",
    "bitrate_switch",
    "error_state_indicator",
    "dlc",
    "channel",
)


def _same(path: Path) -> int:
    ours = list(read_candump(path))
    with can.LogReader(path) as reader:
        theirs = list(reader)
    assert len(ours) == len(theirs)
    for a, b in zip(ours, theirs, strict=True):
        assert [getattr(a, f) for f in FIELDS] == [getattr(b, f) for f in FIELDS]
        assert bytes(a.data) == bytes(b.data) and type(a.data) is type(b.data)
    return len(ours)


def _every_kind_of_frame() -> list[can.Message]:
    rng = random.Random(1)
    frames = []
    for k in range(2000):
        t = 1.7e9 + k * 1e-3
        kind = k % 8
        if kind == 0:
            frames.append(can.Message(timestamp=t, is_error_frame=True))
        elif kind == 1:
            frames.append(
                can.Message(
                    timestamp=t,
                    arbitration_id=0x123,
                    is_remote_frame=True,
                    is_extended_id=False,
                    dlc=rng.randrange(9),
                )
            )
        elif kind == 2:
            n = rng.choice([0, 8, 12, 16, 20, 24, 32, 48, 64])
            frames.append(
                can.Message(
                    timestamp=t,
                    arbitration_id=rng.randrange(1 << 29),
                    is_extended_id=True,
                    is_fd=True,
                    bitrate_switch=rng.random() < 0.5,
                    error_state_indicator=rng.random() < 0.5,
                    data=bytes(rng.randrange(256) for _ in range(n)),
                )
            )
        else:
            extended = rng.random() < 0.3
            n = rng.randrange(9)
            frames.append(
                can.Message(
                    timestamp=t,
                    arbitration_id=rng.randrange(1 << (29 if extended else 11)),
                    is_extended_id=extended,
                    is_rx=rng.random() < 0.7,
                    channel=rng.choice(["can0", "vcan1", 2]),
                    data=bytes(rng.randrange(256) for _ in range(n)),
                )
            )
    return frames


def _write(path: Path, frames: list[can.Message]) -> Path:
    with can.Logger(path) as writer:
        for msg in frames:
            writer.on_message_received(msg)
    return path


def test_every_kind_of_frame_written_by_python_can(tmp_path):
    frames = _every_kind_of_frame()
    assert _same(_write(tmp_path / "all.log", frames)) == len(frames)


def _selected(path: Path, only, block_bytes: int) -> tuple[list[can.Message], int]:
    log = CandumpLog(path, only, block_bytes=block_bytes)
    return list(log), log.skipped


def _expected(path: Path, only) -> list[can.Message]:
    """What `only` must keep: its IDs, error frames, and the file's first and last frame."""
    full = list(read_candump(path))
    return [
        m
        for i, m in enumerate(full)
        if (m.arbitration_id, m.is_extended_id) in only
        or m.is_error_frame
        or i in (0, len(full) - 1)
    ]


def _assert_same_messages(ours: list[can.Message], theirs: list[can.Message]) -> None:
    assert len(ours) == len(theirs)
    for a, b in zip(ours, theirs, strict=True):
        assert [getattr(a, f) for f in FIELDS] == [getattr(b, f) for f in FIELDS]
        assert bytes(a.data) == bytes(b.data)


@pytest.mark.parametrize("block_bytes", [64, 700, 1 << 20])
def test_only_the_mapped_ids_are_built_and_the_rest_counted(tmp_path, block_bytes):
    frames = _every_kind_of_frame()
    # Mapped IDs that occur in the file: standard data and remote frames, extended data
    # and CAN FD frames; small blocks put some in blocks the regex takes, some not.
    only = {(0x123, False), (frames[10].arbitration_id, frames[10].is_extended_id)}
    only |= {(m.arbitration_id, True) for m in frames[2::40] if m.is_extended_id}
    path = _write(tmp_path / "all.log", frames)
    built, skipped = _selected(path, only, block_bytes)
    expected = _expected(path, only)
    _assert_same_messages(built, expected)
    assert skipped == len(frames) - len(expected) > 1000


def test_only_on_lines_in_any_case_and_spacing(tmp_path):
    lines = [
        "(1.000000) can0 5AA#0102",  # first frame: always built
        "(1.001000) can0 0c2#0102030405060708",  # lower-case hex: the mapped 0x0C2
        "(1.002000) can0 0C2#01020304",
        "(1.003000) can0 000000C2#01",  # extended 0xC2: not the mapped standard ID
        "(1.004000) can0 3A0#R",
        "(1.005000) can0 0C2#R",  # remote frame of a mapped ID: built (the gateway ignores it)
        "(1.006000) can0 20000080#0000000000000000",  # error frame: always built
        "(1.007000) can0 7FF#ABC",  # odd digit count, unmapped: counted
        "(1.008000) can1 0C2#0A0B t",
        "(1.009000) can0 123#FF",  # last frame: always built
    ]
    path = tmp_path / "mixed.log"
    path.write_text("\n".join(lines))  # no newline after the last line
    crlf = tmp_path / "crlf.log"
    crlf.write_bytes("\r\n".join(lines).encode() + b"\r\n")  # the regex declines CR
    for log in (path, crlf):
        built, skipped = _selected(log, {(0xC2, False)}, 1 << 20)
        _assert_same_messages(built, _expected(log, {(0xC2, False)}))
        assert (len(built), skipped) == (7, 3)


def test_a_bad_line_among_skipped_ones_is_still_an_error(tmp_path):
    path = tmp_path / "bad.log"
    good = [f"(1.{k:06d}) can0 5{k % 10}0#0102" for k in range(50)]
    for bad in ("(1.5) can0 5X0#0102", "(1.5) can0 500 0102", "(1.5) can0"):
        path.write_text("\n".join([*good[:20], bad, *good[20:]]) + "\n")
        with pytest.raises(ValueError):
            list(CandumpLog(path, {(0xC2, False)}))


def test_candump_lines_without_direction_and_odd_spacing(tmp_path):
    path = tmp_path / "candump.log"
    path.write_text(
        "(1436509052.249713) vcan0 044#2A366C2BBA\n"
        "\n"
        "  (1436509052.250000) vcan0 0F6#\n"
        "(1436509052.449847) vcan0 1FFFFFFF#0102030405060708\n"
        "(1436509052.650000) 0 7FF#R\n"
        "(1436509052.651000) can1 123#R5\n"
        "(1436509052.750000) can1 123##1AABB\n"
        "(1436509052.850000) can1 20000080#0000000000000000\n"
        "(1436509052.950000) can1 123#ABC\n"
        "(1436509053.000000) can1 123#ABCD t\n"
    )
    assert _same(path) == 9


def test_the_bench_log_and_open_log(tmp_path):
    """A slice of the kind of log the benchmark replays; open_log picks the reader."""
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scripts"))
    import bench_log

    _, db = bench_log.bench_database(tmp_path)
    path = tmp_path / "bus.log"
    bench_log.write_log(path, bench_log.make_traffic(db, 2.0))
    assert _same(path) == 4000
    with open_log(path) as reader:
        assert sum(1 for _ in reader) == 4000
    asc = tmp_path / "bus.asc"
    with can.Logger(asc) as writer:
        writer.on_message_received(can.Message(timestamp=1.0, arbitration_id=1, data=b"\x01"))
    with open_log(asc) as reader:
        assert isinstance(reader, can.io.ASCReader)


def test_a_line_it_does_not_expect_is_an_error(tmp_path):
    path = tmp_path / "bad.log"
    path.write_text("(1.0) can0 123 11\n")
    with pytest.raises(ValueError):
        list(read_candump(path))
