"""The columnar replay against the per-frame one: the same files, byte for byte.

Every scenario of rollcan.sim, and logs with every kind of fault the gateway counts
(CRC, length, counter repeated and jumped, sensor-invalid and out-of-range signals,
error, remote and CAN FD frames on mapped IDs, a flagged 29-bit ID, unmapped traffic),
with the replay time rule at work (frames reordered, the clock set back, an outlier
stamp, a gap) and damaged lines, in every format python-can writes, and on the example
cars whose messages stay on the per-frame path (maker checksums, CAN FD).
"""

from __future__ import annotations

import gzip
import json
from pathlib import Path

import can
import numpy as np
import pytest

from rollcan.gateway.config import load_config, load_database
from rollcan.gateway.e2e import compute_crc, crc_function
from rollcan.gateway.step import Gateway
from rollcan.offline.columnar import ColumnarRun
from rollcan.offline.replay import replay
from rollcan.resources import checkout_root
from rollcan.sim.scenarios import SCENARIOS

CRC = crc_function("crc8_sae_j1850")
_VARIES = {"wall_seconds", "times_real_time"}


def replay_both(log: Path, out: Path, config=None) -> tuple[Path, Path]:
    """The log replayed frame by frame and in columns; their output directories."""
    a, b = out / "frames", out / "columns"
    first = replay(log, a, config, progress=None, columnar=False)
    second = replay(log, b, config, progress=None, columnar=True)
    assert first.steps == second.steps > 0
    return a, b


def _content(path: Path) -> bytes:
    """A file's bytes; an .asc without its first line (the date it was written), a .trc
    without its own path (in its header), a .gz decompressed (its header holds a time)."""
    data = path.read_bytes().replace(str(path).encode(), b"")
    if path.suffix == ".gz":
        data = gzip.decompress(data)
    return data.split(b"\n", 1)[1] if path.suffix == ".asc" else data


def assert_same_outputs(a: Path, b: Path) -> dict:
    names = sorted(p.name for p in a.iterdir())
    assert names == sorted(p.name for p in b.iterdir())
    for name in names:
        if name != "summary.json":
            assert _content(a / name) == _content(b / name), name
    sa, sb = (json.loads((d / "summary.json").read_text()) for d in (a, b))
    for key in _VARIES:
        sa.pop(key), sb.pop(key)
    assert sa == sb
    return sa


@pytest.fixture(scope="module")
def fishhook(scenario_files):
    return scenario_files("fishhook", seed=3)


# The calibration drives and parking take half a minute each to simulate.
LONG = {"linear", "linear-multisine", "gentle-linear", "gentle-multisine", "parking"}


@pytest.mark.parametrize(
    "name", [pytest.param(n, marks=pytest.mark.slow) if n in LONG else n for n in SCENARIOS]
)
def test_every_scenario_gives_the_same_files(name, tmp_path, scenario_files) -> None:
    files = scenario_files(name, seed=1)  # simulated once a session (tests/sim use them too)
    summary = assert_same_outputs(*replay_both(files.log, tmp_path))
    assert summary["frames_decoded"] > 0


def _with_crc(msg: can.Message) -> can.Message:
    data = bytearray(msg.data)
    data[0] = compute_crc(data, 0, CRC, msg.arbitration_id & 0xFF)
    msg.data = data
    return msg


def faulty_frames(log: Path) -> list[can.Message]:
    """The log's frames with every kind of fault, unmapped traffic and clock trouble."""
    with can.LogReader(log) as reader:
        frames = list(reader)
    rng = np.random.default_rng(11)
    out: list[can.Message] = []
    for i, msg in enumerate(frames):
        if i % 997 == 13:
            msg.data[0] ^= 0x5A  # CRC
        elif i % 1009 == 7:
            msg.data, msg.dlc = msg.data[:5], 5  # length
        elif i % 1013 == 3:
            out.append(msg)  # the same counter twice (the copy below)
            msg = can.Message(
                timestamp=msg.timestamp,
                arbitration_id=msg.arbitration_id,
                data=bytes(msg.data),
                is_extended_id=msg.is_extended_id,
            )
        elif i % 1019 == 5:
            continue  # a lost frame: the next counter jumps by 2
        elif i % 1021 == 9:
            msg.data[2:4] = b"\xff\x7f"  # the largest value: implausible, CRC made right
            _with_crc(msg)
        elif i % 1031 == 2:
            msg.data[1] &= 0xEF  # bit 12: the sensor's valid bit clear, CRC made right
            _with_crc(msg)
        out.append(msg)
        if i % 7 == 0:  # unmapped, standard and extended
            ident = int(rng.choice([0x100, 0x3A2, 0x7FF, 0x18FF000B]))
            out.append(
                can.Message(
                    timestamp=msg.timestamp,
                    arbitration_id=ident,
                    is_extended_id=ident > 0x7FF,
                    data=bytes(rng.integers(0, 256, int(rng.integers(0, 9))).tolist()),
                )
            )
        if i % 2003 == 100:
            out.append(can.Message(timestamp=msg.timestamp, is_error_frame=True))
            out.append(
                can.Message(
                    timestamp=msg.timestamp,
                    arbitration_id=msg.arbitration_id,
                    is_extended_id=False,
                    is_remote_frame=True,
                    dlc=8,
                )
            )
            out.append(
                can.Message(
                    timestamp=msg.timestamp,
                    arbitration_id=msg.arbitration_id,
                    is_extended_id=False,
                    is_fd=True,
                    data=bytes(12),
                )
            )
    n = len(out)
    mapped = [i for i, m in enumerate(out) if m.arbitration_id in (0xC2, 0x130)]
    for i in mapped[10 : len(mapped) // 5 : 50]:
        out[i].timestamp -= 0.004  # reordered
    for msg in out[n // 3 :]:
        msg.timestamp -= 5.0  # the clock set back
    # An outlier, on a frame every reader gives the clock (a mapped one).
    out[next(i for i in mapped if i > n // 2)].timestamp += 600.0
    for msg in out[2 * n // 3 :]:
        msg.timestamp += 900.0  # a gap: the estimators restart
    return out


def write(frames: list[can.Message], path: Path) -> Path:
    with can.Logger(path) as writer:
        for msg in frames:
            writer.on_message_received(msg)
    return path


@pytest.fixture(scope="module")
def faulty(fishhook, tmp_path_factory) -> list[can.Message]:
    return faulty_frames(fishhook.log)


def test_a_log_with_every_fault_gives_the_same_files(faulty, tmp_path) -> None:
    log = write(faulty, tmp_path / "faulty.log")
    # Lines only the full parser takes, and damage, in the middle of the file.
    lines = log.read_text().splitlines(keepends=True)
    k = len(lines) // 4
    extra = [
        "(1.5) can0 ZZZ#00\n",
        f"{lines[k].split(')')[0]}) can0 4000012C#0011223344556677\n",  # RTR-flagged ID
        "\n",
        f"{lines[k].split(')')[0]}) can0 20000080#0000000000000000\n",  # bus error
    ]
    log.write_text("".join(lines[:k] + extra + lines[k:]))
    summary = assert_same_outputs(*replay_both(log, tmp_path))
    rejected = summary["frames_rejected"]
    for reason in ("crc", "dlc", "counter_repeated", "fd_not_mapped"):
        assert rejected.get(reason, 0) > 0, reason
    assert summary["signals_rejected"] and summary["error_frames"] >= 2  # a bus error line
    kinds = summary["time"]["by_kind"]
    assert kinds.get("clock_back") and kinds.get("outlier") and kinds.get("gap")
    assert summary["time"]["reordered"] > 0
    assert summary["log_file"]["damage"]


@pytest.mark.parametrize("suffix", [".asc", ".blf", ".csv", ".trc", ".log.gz"])
def test_other_formats_with_faults_give_the_same_files(faulty, suffix, tmp_path) -> None:
    frames = [m for m in faulty if not m.is_fd] if suffix in (".trc", ".csv") else faulty
    log = write(frames, tmp_path / f"faulty{suffix}")
    assert_same_outputs(*replay_both(log, tmp_path))


def test_a_gzip_log_cut_short_gives_the_same_files(fishhook, tmp_path) -> None:
    data = gzip.compress(fishhook.log.read_bytes())
    log = tmp_path / "cut.log.gz"
    log.write_bytes(data[: len(data) * 2 // 3])
    summary = assert_same_outputs(*replay_both(log, tmp_path))
    assert not summary["log_file"]["complete"]


CARS = checkout_root() / "examples" / "cars"


@pytest.mark.parametrize("car", ["vw_mqb", "toyota_tss2", "hyundai_canfd"])
def test_messages_left_to_the_per_frame_path_give_the_same_files(car, tmp_path) -> None:
    from tests.gateway.test_real_cars import drive

    config = load_config(CARS / car / "rollcan.toml")
    frames = drive(config, load_database(config.dbc))
    frames[len(frames) // 2].data[0] ^= 1  # a checksum fault somewhere
    log = write(frames, tmp_path / "car.log")
    assert_same_outputs(*replay_both(log, tmp_path, config))
    run = ColumnarRun(Gateway(config), None)  # type: ignore[arg-type]
    if car != "vw_mqb":
        assert run.fallback, "some message of this car stays on the per-frame path"


def features_drive(config) -> list[can.Message]:
    """Five seconds of the features car at 100 Hz (a weave at a steady speed), with the
    multiplexer page no input reads between the pages one does (one counter for both)."""
    import math

    from rollcan.estimation.signals import Input, Inputs
    from rollcan.gateway.input_frame_encoder import InputFrameEncoder

    encoder = InputFrameEncoder(load_database(config.dbc), config.inputs)
    frames = []
    for k in range(500):
        t = 1.0 + 0.01 * k
        wave = math.sin(2 * math.pi * 0.5 * (t - 1.0))
        inputs = Inputs(
            roll_rate=0.05 * wave, yaw_rate=0.2 * wave, ay_m=3.0 * wave, wheel_fl=15.0,
            wheel_fr=15.0 + 0.3 * wave,
        )  # fmt: skip
        inputs.valid = Input(0x1FF)
        frames += encoder.encode_all(inputs, t)
        if k % 3 == 0:
            frames.append(encoder.encode_signals("IMU_MUX", {"PitchRate": 2.0}, t + 0.005, 1))
    return frames


def test_multiplexed_j1939_and_fd_messages_stay_per_frame_and_give_the_same_files(
    tmp_path,
) -> None:
    from rollcan.gateway.config import config_from_dict
    from tests.gateway.features_car import DBC, MAPPING

    (tmp_path / "car.dbc").write_text(DBC)
    config = config_from_dict({"dbc": "car.dbc", **MAPPING}, "test", base_dir=tmp_path)
    frames = features_drive(config)
    frames[len(frames) // 2].data[7] ^= 1  # a CRC fault on some message
    log = write(frames, tmp_path / "car.log")
    summary = assert_same_outputs(*replay_both(log, tmp_path, config))
    decoded = summary["decoded_by_message"]
    assert decoded["IMU_MUX"] > 400 and decoded["VDC2"] > 400 and decoded["WHEELS_FD"] > 400
    # The other page's frames, but the one that carries the CRC fault: rejected, alone:
    # the next IMU_MUX frame's counter (one for both pages) steps over it, which is no
    # counter fault (that frame was received).
    assert summary["frames_rejected"] == {"crc": 1}
    assert summary["ignored_mux"] == {"IMU_MUX": len(range(0, 500, 3)) - 1}
    run = ColumnarRun(Gateway(config), None)  # type: ignore[arg-type]
    assert run.fallback == {
        "IMU_MUX": "multiplexed",
        "VDC2": "J1939 (matched by PGN)",
        "WHEELS_FD": "CAN FD",
    }


def test_estimates_parquet_holds_the_csv_values_to_the_last_bit(faulty, tmp_path) -> None:
    import csv
    import math
    import struct

    import pyarrow.parquet as pq

    log = write(faulty, tmp_path / "faulty.log")
    replay(log, tmp_path / "csv", progress=None, columnar=False)
    replay(log, tmp_path / "pq", progress=None, estimates="parquet")
    with (tmp_path / "csv" / "estimates.csv").open() as f:
        rows = list(csv.reader(f))
    table = pq.read_table(tmp_path / "pq" / "estimates.parquet")
    assert table.column_names == rows[0]
    columns = table.to_pydict()
    assert len(rows) - 1 == table.num_rows > 100

    def bits(x: float) -> bytes:
        return struct.pack("<d", x)

    for j, name in enumerate(rows[0]):
        got = columns[name]
        for i, row in enumerate(rows[1:]):
            text = row[j]
            if isinstance(got[i], float):
                assert bits(got[i]) == bits(float(text)) or (
                    math.isnan(got[i]) and text == "nan"
                ), (name, i)
            else:
                assert str(got[i]) == text, (name, i)
    assert (tmp_path / "csv" / "output.log").read_bytes() == (
        tmp_path / "pq" / "output.log"
    ).read_bytes()


def test_estimates_parquet_row_groups_hold_the_same_table(faulty, tmp_path, monkeypatch) -> None:
    import pyarrow.parquet as pq

    from rollcan.offline import estimates_parquet

    log = write(faulty, tmp_path / "faulty.log")
    replay(log, tmp_path / "one", progress=None, estimates="parquet")
    monkeypatch.setattr(estimates_parquet, "ROWS", 7)  # blocks filled many times over
    replay(log, tmp_path / "many", progress=None, estimates="parquet")
    one = pq.ParquetFile(tmp_path / "one" / "estimates.parquet")
    many = pq.ParquetFile(tmp_path / "many" / "estimates.parquet")
    assert one.metadata.num_row_groups == 1
    assert many.metadata.num_row_groups == -(-one.metadata.num_rows // 7)
    assert many.read().equals(one.read())


def test_counter_jumps_are_counted_alike_on_both_paths(faulty, tmp_path) -> None:
    from rollcan.gateway.config import config_from_dict

    names = ("STEERING", "WHEEL_SPEEDS", "IMU_YAW_ACCEL", "IMU_ROLL")
    tolerant = config_from_dict(
        {"messages": {name: {"max_delta_counter": 3} for name in names}}, "test", tmp_path
    )
    log = write(faulty, tmp_path / "faulty.log")
    strict = assert_same_outputs(*replay_both(log, tmp_path / "strict"))
    summary = assert_same_outputs(*replay_both(log, tmp_path / "tolerant", tolerant))
    jumps = sum(summary["counter_jumps"].values())
    assert not strict["counter_jumps"] and jumps > 0
    # Each frame lost before a good one: rejected with max_delta_counter 1, a jump with 3.
    rejected = strict["frames_rejected"]["counter"] - summary["frames_rejected"].get("counter", 0)
    assert rejected == jumps
    # Those are the two frames faulty_frames drops; the frames rejected for their CRC or
    # length (two each) were received: the counter after them is neither.
    assert jumps == 2 and strict["frames_rejected"]["crc"] == strict["frames_rejected"]["dlc"] == 2


def test_a_classical_payload_over_8_bytes_is_a_length_fault_in_order_on_both_paths(
    fishhook, tmp_path
) -> None:
    """A candump line of 10 bytes on a columnar message's ID (only damage makes one): the
    reader keeps it as a message, yet it is judged with that message's frames, so the
    counter after it, 2 past the last good one, is accepted on both paths alike."""
    lines = fishhook.log.read_text().splitlines(keepends=True)
    i = [k for k, line in enumerate(lines) if " can0 0C2#" in line][100]
    lines[i] = lines[i].replace(" R\n", "").rstrip("\n") + "A5A5 R\n"
    log = tmp_path / "long.log"
    log.write_text("".join(lines))
    summary = assert_same_outputs(*replay_both(log, tmp_path))
    assert summary["frames_rejected"] == {"dlc": 1} and not summary["counter_jumps"]
