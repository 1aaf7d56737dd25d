"""rollcan's candump -L reader yields python-can LogReader's messages (functional, not timed)."""

from __future__ import annotations

import random
from pathlib import Path

import can
import pytest

from rollcan.gateway.candump import open_log, read_candump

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


def test_every_kind_of_frame_written_by_python_can(tmp_path):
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
    path = tmp_path / "all.log"
    with can.Logger(path) as writer:
        for msg in frames:
            writer.on_message_received(msg)
    assert _same(path) == len(frames)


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
