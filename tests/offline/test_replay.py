"""`rollcan replay` and `rollcan evaluate` on a simulated fishhook, in several log formats."""

from __future__ import annotations

import csv
import json
import math

import can
import cantools
import numpy as np
import pytest

from rollcan.cli import main
from rollcan.gateway.candump import read_candump
from rollcan.gateway.config import default_config, project_dbc_path
from rollcan.gateway.e2e import compute_crc, crc_function
from rollcan.gateway.step import Gateway, run_frames
from rollcan.offline.evaluate import evaluate, format_table
from rollcan.offline.replay import ESTIMATE_COLUMNS, estimate_line, replay

CRC = crc_function("crc8_sae_j1850")


@pytest.fixture(scope="module")
def fishhook(scenario_files):
    return scenario_files("fishhook", seed=3)


def read_estimates(path):
    with path.open() as f:
        return list(csv.DictReader(f))


def test_replay_writes_estimates_output_and_summary(fishhook, tmp_path):
    summary = replay(fishhook.log, tmp_path, progress=None).as_dict()
    rows = read_estimates(tmp_path / "estimates.csv")
    assert list(rows[0]) == list(ESTIMATE_COLUMNS)
    assert len(rows) == summary["steps"]
    dt = np.diff([float(r["t"]) for r in rows])
    assert np.allclose(dt, 0.01, atol=1e-9)
    # Every frame is accounted for exactly once.
    rejected = sum(summary["frames_rejected"].values())
    assert summary["frames_read"] == (
        summary["frames_decoded"] + summary["frames_ignored"] + rejected + summary["error_frames"]
    )
    assert summary["frames_read"] > 1000 and rejected == 0
    # The output log holds three CRC-protected frames per step (ROLLCAN_STATE,
    # ROLLCAN_WARNING, ROLLCAN_ROAD) that decode with cantools.
    db = cantools.database.load_file(project_dbc_path())
    out = list(can.LogReader(tmp_path / "output.log"))
    assert len(out) == 3 * summary["steps"] == summary["frames_written"]
    ids = [m.arbitration_id for m in out]
    assert ids == [0x3A0, 0x3A1, 0x3A2] * summary["steps"]
    for msg in out:
        assert msg.data[0] == compute_crc(msg.data, 0, CRC, msg.arbitration_id & 0xFF)
    states = [db.decode_message(m.arbitration_id, m.data) for m in out if m.arbitration_id == 0x3A0]
    peak = max(abs(s["RollAngle"]) for s in states)
    est_peak = max(abs(float(r["phi"])) for r in rows) * 180 / math.pi
    assert peak == pytest.approx(est_peak, abs=0.01)  # within the DBC's 0.01 deg quantum


def test_replay_is_the_gateway_step_on_log_time(fishhook, tmp_path):
    # The offline driver and `replay` must give the same frames: one path for both.
    replay(fishhook.log, tmp_path, progress=None)
    with can.LogReader(fishhook.log) as reader:
        direct = [f for r in run_frames(Gateway(default_config()), reader) for f in r.frames]
    written = list(can.LogReader(tmp_path / "output.log"))
    assert [bytes(m.data) for m in written] == [bytes(m.data) for m in direct]


def test_unmapped_traffic_is_counted_and_changes_nothing(fishhook, tmp_path):
    """A .log with other ECUs' frames: replay builds only the mapped IDs' messages.

    The reference is the gateway fed every frame of the same file (full parser): the
    estimates.csv text, the output frames and every count must be the same.
    """
    with can.LogReader(fishhook.log) as reader:
        frames = list(reader)
    t0, t1 = frames[0].timestamp, frames[-1].timestamp
    rng = np.random.default_rng(5)
    other = [
        can.Message(
            timestamp=t,
            arbitration_id=int(i),
            is_extended_id=bool(i > 0x7FF),
            data=bytes(rng.integers(0, 256, 8).tolist()),
        )
        for t, i in zip(
            np.sort(rng.uniform(t0 - 0.05, t1 + 0.05, 5 * len(frames))),
            rng.choice([0x100, 0x3A2, 0x7FF, 0x18FF000B], 5 * len(frames)),
            strict=True,
        )
    ]
    other.append(can.Message(timestamp=t1, is_error_frame=True))
    mixed = sorted(frames + other, key=lambda m: m.timestamp)
    assert mixed[0] in other and mixed[-1] in other  # the step clock's ends are unmapped
    path = tmp_path / "mixed.log"
    with can.Logger(path) as writer:
        for msg in mixed:
            writer.on_message_received(msg)

    summary = replay(path, tmp_path / "out", progress=None).as_dict()
    reference = Gateway(default_config())
    results = list(run_frames(reference, read_candump(path)))
    text = (tmp_path / "out" / "estimates.csv").read_bytes().decode()
    assert text.split("\r\n", 1)[1] == "".join(estimate_line(r) for r in results)
    written = list(can.LogReader(tmp_path / "out" / "output.log"))
    assert [bytes(m.data) for m in written] == [bytes(f.data) for r in results for f in r.frames]
    counts = reference.counts
    assert summary["frames_read"] == len(mixed) == counts.received
    assert summary["frames_ignored"] == counts.ignored >= len(other) - 1
    assert summary["frames_decoded"] == counts.decoded == len(frames)
    assert summary["error_frames"] == counts.error_frames == 1


def test_estimate_lines_are_what_csv_writes():
    """estimate_line joins the row by hand; csv.writer must give the same text."""
    import io

    from rollcan.estimation.signals import Estimator, Input, Inputs, States, WarningLevel
    from rollcan.gateway.step import StepResult

    rng = np.random.default_rng(2)
    specials = [0.0, -0.0, 1e-300, -1e300, 5e-324, math.nan, math.inf, -math.inf, 0.1, 1 / 3]
    names = [f for f in States.__slots__ if isinstance(getattr(States(), f), float)]
    for k in range(300):
        states = States()
        for name in names:
            value = float(rng.normal(0, 10.0 ** rng.integers(-8, 8)))
            setattr(states, name, specials[k % len(specials)] if k % 3 == 0 else value)
        states.warning_level = WarningLevel(k % 4)
        states.wheel_lift = k % 5 == 0
        states.phi_source, states.vy_source = Estimator(k % 9), Estimator((k + 4) % 9)
        result = StepResult(1.7e9 + k / 100, 0.01, Inputs(), states, Input(k % 512))
        buffer = io.StringIO()
        row = [result.now]
        row += [float(getattr(states, c.lower())) for c in ESTIMATE_COLUMNS[1:-5]]
        row += [int(states.warning_level), int(states.wheel_lift)]
        row += [states.phi_source.name, states.vy_source.name]
        csv.writer(buffer).writerow([*row, int(result.faults)])
        assert estimate_line(result) == buffer.getvalue()


@pytest.mark.parametrize("suffix", [".asc", ".blf", ".csv", ".log.gz"])
def test_replay_reads_other_formats_to_the_same_estimates(fishhook, tmp_path, suffix):
    converted = tmp_path / f"fishhook{suffix}"
    with can.LogReader(fishhook.log) as reader, can.Logger(converted) as writer:
        for msg in reader:
            writer.on_message_received(msg)
    replay(fishhook.log, tmp_path / "ref", progress=None)
    replay(converted, tmp_path / "conv", progress=None)
    ref = read_estimates(tmp_path / "ref" / "estimates.csv")
    conv = read_estimates(tmp_path / "conv" / "estimates.csv")
    assert len(ref) == len(conv)
    # Formats store timestamps with different resolutions (asc: 1 us, blf: 10 us).
    phi_ref = np.array([float(r["phi"]) for r in ref])
    phi_conv = np.array([float(r["phi"]) for r in conv])
    assert np.max(np.abs(phi_ref - phi_conv)) < 1e-3
    assert (tmp_path / "conv" / f"output{suffix}").is_file()


def test_corrupted_frames_are_counted_by_reason(fishhook, tmp_path):
    bad_log = tmp_path / "bad.log"
    with can.LogReader(fishhook.log) as reader, can.Logger(bad_log) as writer:
        for i, msg in enumerate(reader):
            if i == 200:
                msg.data[0] ^= 0xFF  # a bad CRC
            if i == 300:
                msg.data = msg.data[:3]  # a short frame
                msg.dlc = 3
            writer.on_message_received(msg)
        writer.on_message_received(can.Message(timestamp=msg.timestamp, arbitration_id=0x7FF))
    summary = replay(bad_log, tmp_path / "out", progress=None).as_dict()
    assert summary["frames_rejected"].get("crc") == 1
    assert summary["frames_rejected"].get("dlc") == 1
    assert summary["frames_ignored"] == 1


@pytest.mark.parametrize("suffix", [".log", ".blf"])
def test_one_bad_crc_and_one_short_frame_lose_those_two_frames_only(fishhook, tmp_path, suffix):
    """Only bad frames are lost: a frame rejected for its CRC or its length was received,
    so the next good frame of its message, whose counter steps over it, is no counter
    fault. On both replay paths the two bad frames are rejected and every other decoded."""
    db = cantools.database.load_file(project_dbc_path())
    with can.LogReader(fishhook.log) as reader:
        frames = list(reader)
    ids = [m.arbitration_id for m in frames]
    steering, imu = db.get_message_by_name("STEERING"), db.get_message_by_name("IMU_YAW_ACCEL")
    bad_crc = ids.index(steering.frame_id, len(frames) // 3)
    short = ids.index(imu.frame_id, 2 * len(frames) // 3)
    frames[bad_crc].data[0] ^= 0x5A  # the CRC byte
    frames[short].data, frames[short].dlc = frames[short].data[:5], 5
    for i, message in ((bad_crc, steering), (short, imu)):
        # The premise: the message's next frame's counter is 2 past the last good one's.
        before = max(j for j in range(i) if ids[j] == message.frame_id)
        after = ids.index(message.frame_id, i + 1)
        counter = f"{message.name}_COUNTER"
        values = [db.decode_message(ids[j], frames[j].data)[counter] for j in (before, after)]
        assert (values[1] - values[0]) % 16 == 2
    log = tmp_path / f"bad{suffix}"
    with can.Logger(log) as writer:
        for msg in frames:
            writer.on_message_received(msg)
    for path, flags in (("columns", []), ("frames", ["--per-frame"])):
        assert main(["replay", str(log), "-o", str(tmp_path / path), *flags]) == 0
        summary = json.loads((tmp_path / path / "summary.json").read_text())
        assert summary["frames_rejected"] == {"crc": 1, "dlc": 1}, path
        assert summary["signals_rejected"] == {} and summary["counter_jumps"] == {}, path
        assert summary["frames_read"] == len(frames), path
        assert summary["frames_decoded"] == len(frames) - 2, path


def test_evaluate_compares_with_truth_and_cli_prints_the_table(fishhook, tmp_path, capsys):
    assert main(["replay", str(fishhook.log), "-o", str(tmp_path)]) == 0
    result = evaluate(tmp_path / "estimates.csv", fishhook.truth, skip=1.0)
    e2 = result.figure("E2_phi")
    assert 0 < e2.rms < e2.truth_peak  # a real comparison: errors below the signal
    assert result.figure("vy_new").rms < result.figure("vy_old").rms  # paper finding 5
    assert main(["evaluate", str(tmp_path), str(fishhook.truth)]) == 0
    out = capsys.readouterr().out
    assert "| roll (deg) | E2_phi |" in out
    assert "first wheel lift" in out
    assert format_table(result).count("\n") > 15


def test_replay_refuses_a_missing_log(tmp_path, capsys):
    assert main(["replay", str(tmp_path / "nope.log"), "-o", str(tmp_path)]) == 2
    assert "no such log file" in capsys.readouterr().err


def test_summary_json_is_valid(fishhook, tmp_path):
    replay(fishhook.log, tmp_path, progress=None)
    data = json.loads((tmp_path / "summary.json").read_text())
    assert data["steps"] > 0 and "warnings" in data and "fault_intervals" in data


def test_a_two_channel_log_replays_one_channel_and_writes_on_it(fishhook, tmp_path):
    """The same frames on can0 and can1: without --channel every frame comes twice (its
    counter repeats); with it, one channel replays clean and the outputs carry its name."""
    lines = [line for line in fishhook.log.read_text().splitlines() if line.strip()]
    both = tmp_path / "both.log"
    both.write_text("".join(f"{line}\n{line.replace(' can0 ', ' can1 ')}\n" for line in lines))
    assert " can0 " in lines[0]
    mixed = replay(both, tmp_path / "mixed", progress=None).as_dict()
    assert sum(mixed["frames_rejected"].values()) > 100  # each repeat: a counter reject
    assert main(["replay", str(both), "--channel", "can1", "-o", str(tmp_path / "one")]) == 0
    one = json.loads((tmp_path / "one" / "summary.json").read_text())
    single = replay(fishhook.log, tmp_path / "single", progress=None).as_dict()
    assert sum(one["frames_rejected"].values()) == 0
    assert one["frames_decoded"] == single["frames_decoded"]
    assert one["frames_other_channel"] == len(lines)
    assert one["frames_read"] == 2 * len(lines)
    out = list(can.LogReader(tmp_path / "one" / "output.log"))
    assert out and {m.channel for m in out} == {"can1"}
