"""Phase 2: `rollcan run` on vcan0 (interface socketcan) against can-utils and the kernel.

One daemon serves the whole module, in file order: a scenario replayed with canplayer,
then malformed frames, unrelated traffic, a link outage, and SIGTERM last. The VM runs
an order of magnitude or more slower than the host, so the daemon runs at 10 Hz (rate_hz
in its config) rather than 100 Hz, and canplayer replays the simulator's fishhook 8x
slower than recorded (tests/vm/scenario.py: about 45 instead of 350 frames/s, message
periods and timeouts stretched to match). Comparisons are of function (values, levels,
counts), never of host-speed timing, except that sending resumes within 1 s of the link
returning, and SIGTERM ends the daemon within GUEST_SLOWDOWN times the host's promise of
1 s (which tests/gateway/test_cli_run.py holds on the host).
"""

from __future__ import annotations

import itertools
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import can
import cantools
import pytest

from rollcan.gateway import e2e
from rollcan.gateway.config import load_config
from rollcan.gateway.step import Gateway
from tests.vm.canbus import CHANNEL, Candump, cansend, ip_link
from tests.vm.compare import REACH, compare_with_replay
from tests.vm.daemon import ROAD_ID, STATE_ID, WARNING_ID, Daemon, Health, outputs
from tests.vm.scenario import write_gateway_config, write_slowed_log

RATE_HZ = 10.0
PERIOD = 1.0 / RATE_HZ
DBC = Path(__file__).resolve().parents[2] / "dbc" / "rollcan.dbc"
DB = cantools.database.load_file(DBC)
INPUT_IDS = {m.frame_id for m in DB.messages if "VEHICLE" in m.senders}


@pytest.fixture(scope="module")
def workdir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("daemon")


@pytest.fixture(scope="module")
def scenario(workdir: Path) -> Path:
    """The simulator's fishhook, as a candump -L log.

    scripts/socketcan-vm-test writes it on the host before booting (ROLLCAN_VM_SCENARIO):
    the simulator takes minutes in the emulated guest.
    """
    given = os.environ.get("ROLLCAN_VM_SCENARIO")
    if given:
        return Path(given)
    subprocess.run(
        [
            sys.executable,
            "-m",
            "rollcan",
            "simulate",
            "fishhook",
            "-o",
            str(workdir),
            "--format",
            "log",
        ],
        check=True,
        capture_output=True,
        text=True,
    )
    log = workdir / "fishhook.log"
    assert log.stat().st_size > 0
    return log


@pytest.fixture(scope="module")
def config_file(workdir: Path) -> Path:
    return write_gateway_config(
        workdir / "gateway.toml", RATE_HZ, health_interval=0.5, stats_file=workdir / "stats.json"
    )


@pytest.fixture(scope="module")
def daemon(workdir: Path, config_file: Path) -> Iterator[Daemon]:
    proc = Daemon(config_file, workdir / "rollcan-run.log", workdir / "stats.json")
    try:
        proc.start()
        yield proc
    finally:
        proc.kill()


@dataclass
class Replay:
    log: list[can.Message]
    """The scenario log as written."""
    recorded: list[can.Message]
    """What candump saw while canplayer replayed it (inputs and rollcan's outputs)."""
    before: Health
    after: Health


@pytest.fixture(scope="module")
def replay(daemon: Daemon, scenario: Path, workdir: Path) -> Replay:
    slowed = write_slowed_log(scenario, workdir / f"{scenario.stem}-slowed.log")
    log = list(can.LogReader(slowed))
    log_channel = slowed.read_text().split(None, 2)[1]
    before = daemon.next_health()
    with Candump(workdir / "replay.candump.log") as dump:
        time.sleep(1.0)  # some steps with no input, as the daemon has had since its start
        subprocess.run(
            ["canplayer", "-I", str(slowed), f"{CHANNEL}={log_channel}"],
            check=True,
            timeout=120,
        )
        time.sleep(1.0)
        dump.stop()
        recorded = dump.frames()
    return Replay(log, recorded, before, daemon.next_health())


def _inputs(frames: list[can.Message]) -> list[can.Message]:
    return [f for f in frames if not f.is_extended_id and f.arbitration_id in INPUT_IDS]


def _decode(frames: list[can.Message], frame_id: int) -> list[tuple[float, dict]]:
    return [
        (f.timestamp, DB.decode_message(frame_id, f.data, decode_choices=False))
        for f in frames
        if f.arbitration_id == frame_id
    ]


def _gateway(config_file: Path) -> Gateway:
    """The gateway the daemon runs: the same config file, any bus."""
    config = load_config(config_file)
    assert config.rate_hz == RATE_HZ
    return Gateway(config)


def test_replayed_scenario_reaches_the_daemon_whole(replay: Replay) -> None:
    recorded = _inputs(replay.recorded)
    assert [(f.arbitration_id, bytes(f.data)) for f in recorded] == [
        (f.arbitration_id, bytes(f.data)) for f in replay.log
    ], "canplayer -> vcan0 -> candump lost or changed frames"
    assert replay.after.decoded - replay.before.decoded == len(replay.log)
    assert replay.after.rejected == replay.before.rejected
    assert replay.after.ignored == replay.before.ignored
    # The guest keeps up at this rate: few skipped deadlines while the log played.
    steps = RATE_HZ * (replay.log[-1].timestamp - replay.log[0].timestamp)
    overruns = replay.after.overruns - replay.before.overruns
    print(f"{len(replay.log)} frames decoded; {overruns} of {steps:.0f} deadlines skipped")
    assert overruns <= 0.25 * steps, "the guest could not keep up (see scenario.py)"


def test_outputs_carry_a_valid_crc_and_alive_counter(replay: Replay) -> None:
    crc = e2e.crc_function("crc8_sae_j1850")
    for frame_id, counter in (
        (STATE_ID, "ROLLCAN_STATE_COUNTER"),
        (WARNING_ID, "ROLLCAN_WARNING_COUNTER"),
        (ROAD_ID, "ROLLCAN_ROAD_COUNTER"),
    ):
        frames = [f for f in outputs(replay.recorded) if f.arbitration_id == frame_id]
        assert len(frames) > RATE_HZ * 3
        for f in frames:
            assert f.data[0] == e2e.compute_crc(f.data, 0, crc, frame_id & 0xFF)
        counters = [d[counter] for _, d in _decode(frames, frame_id)]
        assert all(b == (a + 1) % 16 for a, b in itertools.pairwise(counters))


def test_daemon_frames_match_an_offline_replay_of_the_log(
    replay: Replay, config_file: Path
) -> None:
    """The daemon vs run_frames over the same log (what `rollcan replay` does)."""
    result = compare_with_replay(DB, _gateway(config_file), replay.log, replay.recorded)
    steps = RATE_HZ * (replay.log[-1].timestamp - replay.log[0].timestamp)
    print(
        f"compared {result.compared} of {steps:.0f} steps ({result.after_gap} after skipped "
        f"deadlines left out); level onsets daemon {result.live_onsets}, "
        f"offline {result.offline_onsets}"
    )
    assert result.compared >= 0.7 * steps, f"{result.after_gap} steps after skipped deadlines"
    assert result.live_max_level == result.offline_max_level >= 2
    for level, step in result.offline_onsets.items():
        assert abs(result.live_onsets.get(level, -99) - step) <= REACH, (
            f"level {level}: daemon from step {result.live_onsets.get(level)}, offline {step}"
        )
    assert not result.misses, (
        f"{len(result.misses)} differences in {result.compared} steps:\n"
        + "\n".join(result.misses[:20])
    )


def _steering_frame(log: list[can.Message]) -> bytes:
    return next(bytes(f.data) for f in log if f.arbitration_id == 0x0C2)


def test_malformed_and_bad_crc_frames_are_counted_and_ignored(
    daemon: Daemon, replay: Replay, workdir: Path
) -> None:
    good = _steering_frame(replay.log)
    bad_crc = bytes([good[0] ^ 0xFF]) + good[1:]
    before = daemon.next_health()
    with Candump(workdir / "malformed.candump.log") as dump:
        cansend(f"0C2#{good[:3].hex()}")  # STEERING is 8 bytes long in the DBC
        cansend(f"0C2#{bad_crc.hex()}")
        cansend("0C2#R")  # a remote frame of a mapped ID passes the kernel filter
        injected = time.time()
        after = daemon.next_health()
        dump.stop()
        recorded = dump.frames()
    assert after.rejected["dlc"] - before.rejected["dlc"] == 1
    assert after.rejected["crc"] - before.rejected["crc"] == 1
    assert sum(after.rejected.values()) - sum(before.rejected.values()) == 2
    assert after.ignored - before.ignored == 1, "the remote frame was not counted as ignored"
    assert after.decoded == before.decoded, "a rejected frame was decoded"
    assert daemon.alive()
    sent_after = [f for f in outputs(recorded) if f.timestamp > injected]
    # It keeps stepping and sending: at least half its rate over the stats interval.
    assert len(sent_after) >= RATE_HZ * 0.5, f"{len(sent_after)} frames after the injection"


def _kernel_receivers(channel: str = CHANNEL) -> dict[tuple[str, int, int], int]:
    """Filtered CAN_RAW receivers on `channel`: (list, can_id, mask) -> matches, from /proc."""
    found: dict[tuple[str, int, int], int] = {}
    for path in sorted(Path("/proc/net/can").glob("rcvlist_*")):
        for line in path.read_text().splitlines():
            fields = line.split()
            if len(fields) >= 7 and fields[0] == channel and fields[-1] == "raw":
                key = (path.name, int(fields[1], 16), int(fields[2], 16))
                found[key] = found.get(key, 0) + int(fields[5])
    return found


def test_kernel_filters_keep_unrelated_traffic_from_the_daemon(
    daemon: Daemon, workdir: Path
) -> None:
    receivers = _kernel_receivers()
    # Filtered lists only: rcvlist_all holds candump's, rcvlist_err python-can's error mask.
    daemon_filters = {
        k: v for k, v in receivers.items() if k[0] not in ("rcvlist_all", "rcvlist_err")
    }
    assert {can_id for _, can_id, _ in daemon_filters} == INPUT_IDS, receivers
    before = daemon.next_health()
    # 0x3A3: beside rollcan's own IDs (0x3A0-0x3A2, which `outputs` counts as the daemon's)
    unrelated = [["-I", "0C3"], ["-I", "3A3"], ["-I", "7FE"], ["-e", "-I", "000000C2"]]
    unrelated += [["-e", "-I", "1F0001A0"]]  # 29-bit IDs whose low 11 bits are mapped
    with Candump(workdir / "unrelated.candump.log") as dump:
        for args in unrelated:
            subprocess.run(["cangen", CHANNEL, "-g", "1", "-n", "50", *args], check=True)
        after = daemon.next_health()
        dump.stop()
        seen_by_candump = len(dump.frames()) - len(outputs(dump.frames()))
    assert seen_by_candump == 50 * len(unrelated), "the unrelated traffic did not happen"
    # The daemon's counters: nothing received at all (each frame would count somewhere).
    assert (after.decoded, after.ignored, after.error_frames) == (
        before.decoded,
        before.ignored,
        before.error_frames,
    )
    assert after.rejected == before.rejected
    # The kernel's side: the daemon's filters matched none of it ...
    matches = {k: v for k, v in _kernel_receivers().items() if k in daemon_filters}
    assert matches == daemon_filters
    # ... and a mapped ID still gets through (a short STEERING frame: counted as DLC).
    cansend("0C2#01")
    assert daemon.next_health().rejected["dlc"] == before.rejected["dlc"] + 1
    assert sum(_kernel_receivers()[k] for k in daemon_filters) == sum(daemon_filters.values()) + 1


OUTAGE = 3.0
"""s the link stays down: long enough for the daemon's reopen back-off to reach 3.2 s."""
AFTER_OUTAGE = 5.0
"""s recorded after the link is back."""


@dataclass
class Outage:
    down: float
    up: float
    """time.time() when `ip link set down` / `up` returned (candump's clock)."""
    recorded: list[can.Message]
    """rollcan's frames from 0.5 s before the outage to AFTER_OUTAGE s after it."""
    before: Health
    after: Health
    alive: bool


@pytest.fixture(scope="module")
def outage(daemon: Daemon, workdir: Path) -> Outage:
    before = daemon.next_health()
    with Candump(workdir / "outage.candump.log") as dump:
        time.sleep(0.5)
        ip_link("set", CHANNEL, "down")
        down = time.time()
        time.sleep(OUTAGE)
        ip_link("set", CHANNEL, "up")
        up = time.time()
        time.sleep(AFTER_OUTAGE)
        dump.stop()
        recorded = outputs(dump.frames())
    alive = daemon.alive()
    return Outage(down, up, recorded, before, daemon.next_health() if alive else before, alive)


def test_link_outage_leaves_the_daemon_running_and_is_flagged(
    outage: Outage, daemon: Daemon
) -> None:
    assert outage.alive, daemon.tail()
    assert not [f for f in outage.recorded if outage.down + 0.2 < f.timestamp < outage.up]
    resumed = [f for f in outage.recorded if f.timestamp > outage.up]
    assert resumed, f"nothing sent in {AFTER_OUTAGE} s after the link came back"
    warnings = [d for _, d in _decode(resumed, WARNING_ID)]
    assert warnings[0]["FaultBus"] == 1, "the first warning after the outage does not flag it"
    assert warnings[-1]["FaultBus"] == 0, "FaultBus still set long after the link came back"
    last_second = [f for f in resumed if f.timestamp > outage.up + AFTER_OUTAGE - 1.0]
    # three frames a step: ROLLCAN_STATE, ROLLCAN_WARNING, ROLLCAN_ROAD
    assert len(last_second) >= 3 * RATE_HZ * 0.8, "not back to its rate after the outage"
    assert outage.after.bus_errors > outage.before.bus_errors, "the outage was not counted"


def test_sending_resumes_within_a_second_of_the_link_returning(outage: Outage) -> None:
    resumed = [f for f in outage.recorded if f.timestamp > outage.up]
    assert resumed, f"nothing sent in {AFTER_OUTAGE} s after the link came back"
    delay = resumed[0].timestamp - outage.up
    print(f"first frame {delay:.2f} s after the link came back ({OUTAGE:g} s outage)")
    assert delay < 1.0, f"first frame {delay:.2f} s after the link came back"


GUEST_SLOWDOWN = 10.0
"""How much longer the emulated guest may take than the host, where Python runs an order
of magnitude or more slower; the host's exit is the 1 s promise itself."""


def test_sigterm_ends_the_daemon_with_status_0_in_guest_time(daemon: Daemon) -> None:
    bound = GUEST_SLOWDOWN * 1.0
    status, took = daemon.terminate(timeout=3 * bound)
    print(f"SIGTERM: status {status} after {took:.2f} s (guest bound {bound:g} s)")
    assert status == 0, daemon.tail()
    assert took < bound, f"took {took:.2f} s"
