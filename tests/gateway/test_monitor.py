"""`rollcan monitor` against a real daemon on python-can's virtual bus."""

from __future__ import annotations

import io
import os
import threading
from collections.abc import Iterator
from contextlib import contextmanager

import can
import pytest

from rollcan.cli import main
from rollcan.gateway.config import GatewayConfig, config_from_dict, with_bus
from rollcan.gateway.daemon import Daemon
from rollcan.gateway.monitor import OutputMonitor, run_monitor
from rollcan.gateway.notify import SystemdNotifier
from rollcan.gateway.step import Gateway
from tests.gateway.maker_layouts import LAYOUTS, maker_dbc, output_keys
from tests.gateway.scenario import left_turn, synthesise


@contextmanager
def daemon_in_a_left_turn(config: GatewayConfig, seconds: float) -> Iterator[Daemon]:
    """The daemon on `config`'s virtual channel while a left turn plays there."""
    daemon = Daemon(config, notifier=SystemdNotifier({}))
    thread = threading.Thread(target=daemon.run)
    thread.start()
    log = synthesise(config, left_turn, seconds)

    def play() -> None:
        with can.Bus(interface="virtual", channel=config.bus.channel) as bus:
            for msg in can.MessageSync(log, timestamps=True):
                bus.send(msg)

    player = threading.Thread(target=play)
    try:
        assert daemon.running.wait(5.0) and daemon.link.opened.wait(5.0)
        player.start()
        yield daemon
    finally:
        if player.is_alive() or player.ident is not None:
            player.join(seconds + 5.0)
        daemon.stop()
        thread.join(5.0)


@pytest.fixture
def config(project_config: GatewayConfig, channel: str) -> GatewayConfig:
    return with_bus(project_config, channel=channel)


def test_once_shows_the_daemons_left_turn(config: GatewayConfig) -> None:
    out = io.StringIO()
    with daemon_in_a_left_turn(config, 3.0):
        threading.Event().wait(1.5)  # s: past the steering ramp, roll near its steady value
        status = run_monitor(config, out, once=True, duration=5.0)
    assert status == 0
    fields = dict(item.split("=", 1) for item in out.getvalue().split(" | ")[0].split())
    assert float(fields["roll"].removesuffix("deg")) > 1.0  # left turn: right side down
    assert fields["level"] == "NONE" and fields["faults"] == "none"
    assert float(fields["v_x"].removesuffix("m/s")) == pytest.approx(15.0, abs=0.2)
    assert "crc_err 0 counter_err 0" in out.getvalue()


def test_line_mode_gives_a_line_a_refresh_with_the_frame_rate(config: GatewayConfig) -> None:
    out = io.StringIO()
    with daemon_in_a_left_turn(config, 2.0):
        status = run_monitor(config, out, duration=1.2, refresh=0.25)
    lines = out.getvalue().splitlines()
    assert status == 0 and len(lines) >= 4
    rate = float(lines[-1].split("ROLLCAN_STATE")[1].split("/s")[0])
    assert 60.0 < rate < 140.0  # /s: the daemon's 100 Hz, give or take the machine


def test_a_terminal_gets_the_view_redrawn_in_place(config: GatewayConfig) -> None:
    master, slave = os.openpty()
    chunks: list[bytes] = []

    def read() -> None:  # the terminal's side, until the monitor's end closes
        while True:
            try:
                chunk = os.read(master, 65536)
            except OSError:  # EIO once the slave side is closed
                return
            if not chunk:
                return
            chunks.append(chunk)

    reader = threading.Thread(target=read)
    reader.start()
    with os.fdopen(slave, "w") as tty, daemon_in_a_left_turn(config, 1.5):
        assert tty.isatty()
        status = run_monitor(config, tty, duration=0.9, refresh=0.2)
    reader.join(5.0)
    os.close(master)
    text = b"".join(chunks).decode()
    assert status == 0
    assert text.count("rollcan monitor on virtual") >= 3
    lines = len(text.split("rollcan monitor on virtual")[1].split("\n")) - 1
    assert f"\x1b[{lines}F" in text, "no cursor-up over the previous view"


def test_crc_and_counter_errors_are_counted(config: GatewayConfig) -> None:
    gateway = Gateway(config)
    frames = [f for k in range(3) for f in gateway.step(0.01 * k, 0.01).frames]
    state_frames = [f for f in frames if f.arbitration_id == 928]
    monitor = OutputMonitor(config)
    for f in state_frames[:2]:
        assert monitor.on_frame(f, 0.0)
    good = state_frames[2]
    data = bytearray(good.data)
    data[0] ^= 0xFF
    bad = can.Message(arbitration_id=good.arbitration_id, data=data, is_extended_id=False)
    monitor.on_frame(bad, 0.1)
    monitor.on_frame(state_frames[2], 0.2)  # a good CRC, but the counter repeats
    assert (monitor.state.frames, monitor.state.crc_errors) == (4, 1)
    assert monitor.state.counter_errors == 1
    other = can.Message(arbitration_id=0x0C2, data=bytes(8), is_extended_id=False)
    assert not monitor.on_frame(other, 0.3)


def test_no_daemon_means_status_1_and_a_reason(config: GatewayConfig) -> None:
    out = io.StringIO()
    assert run_monitor(config, out, duration=0.3) == 1
    said = out.getvalue()
    assert said.startswith(f"no rollcan frames on virtual {config.bus.channel} in 0.3 s (")
    assert "one process only" in said and said.count("\n") == 1  # why, on the virtual bus


def test_cli_monitor_once(config: GatewayConfig, capsys) -> None:
    with daemon_in_a_left_turn(config, 2.0):
        status = main(
            ["monitor", "--interface", "virtual", "--channel", config.bus.channel, "--once"]
        )
    assert status == 0
    assert "ROLLCAN_WARNING" in capsys.readouterr().out


@pytest.mark.parametrize("maker", sorted(LAYOUTS))
def test_outputs_with_a_makers_checksum_and_j1939_ids_are_checked_as_sent(
    tmp_path, maker: str
) -> None:
    """The monitor takes the [output]'s IDs, checksum and counter signals, not the project
    DBC's: frames with a car maker's checksum on J1939 IDs pass, a flipped bit does not."""
    layout = LAYOUTS[maker]
    output = {**output_keys(layout, maker_dbc(layout, tmp_path)), "source_address": 0x80,
              "priority": 6, "state_pgn": 0xFF10, "warning_pgn": 0xFF11}  # fmt: skip
    config = config_from_dict({"output": output}, "test", base_dir=tmp_path)
    gateway = Gateway(config)
    frames = [f for k in range(20) for f in gateway.step(0.01 * k, 0.01).frames]
    assert all(f.is_extended_id and f.arbitration_id & 0xFF == 0x80 for f in frames)
    monitor = OutputMonitor(config)
    assert {f["can_id"] for f in monitor.can_filters()} == {f.arbitration_id for f in frames}
    for k, f in enumerate(frames):
        assert monitor.on_frame(f, 0.01 * k)
    assert monitor.complete and monitor.fields()["level"]
    for view in (monitor.state, monitor.warning):
        assert (view.frames, view.crc_errors, view.counter_errors) == (20, 0, 0)
    last = frames[-2]
    data = bytearray(last.data)
    data[layout.first_data_bit // 8 + 1] ^= 0x01  # a data bit, not the checksum
    bad = can.Message(arbitration_id=last.arbitration_id, data=data, is_extended_id=True,
                      is_fd=last.is_fd)  # fmt: skip
    monitor.on_frame(bad, 1.0)
    assert monitor.state.crc_errors == 1
