"""The progress line: percentage and ETA on a terminal (a real pty), nothing elsewhere."""

from __future__ import annotations

import io
import os
import re
import select
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TextIO

import pytest

from rollcan.progress import Progress


@contextmanager
def terminal() -> Iterator[tuple[TextIO, TextIO]]:
    """A pseudo-terminal: (the side a command writes to, the side that reads the screen)."""
    main, side = os.openpty()
    writer = os.fdopen(side, "w", buffering=1)
    reader = os.fdopen(main, "r")
    try:
        yield writer, reader
    finally:
        writer.close()
        reader.close()


def _screen(reader: TextIO, quiet: float = 0.3) -> str:
    """What the terminal shows: read until nothing more comes for `quiet` s (the kernel
    hands a pty's output to the reading side a moment after it is written)."""
    chunks = []
    while select.select([reader.fileno()], [], [], quiet)[0]:
        chunks.append(os.read(reader.fileno(), 1 << 20))
    return b"".join(chunks).decode()


class Clock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def test_on_a_terminal_it_shows_percentage_and_eta() -> None:
    clock = Clock()
    with terminal() as (tty, screen):
        bar = Progress("replay", tty, interval=0.5, clock=clock)
        assert bar.enabled
        clock.now = 10.0
        bar.update(0.25, "30.0 s of log")
        clock.now = 10.1
        bar.update(0.5)  # within the interval: not drawn
        clock.now = 20.0
        bar.update(0.5, "60.0 s of log")
        bar.done()
        text = _screen(screen)
    lines = [line for line in re.split(r"[\r\n]+", text) if line]
    assert lines[0].startswith("replay:  25.0% 30.0 s of log, ETA 0:30 (0:10 so far)")
    assert lines[1].startswith("replay:  50.0% 60.0 s of log, ETA 0:20 (0:20 so far)")
    assert len(lines) == 2 and text.endswith("\n")


def test_without_a_total_it_shows_what_is_done_without_eta() -> None:
    bar = Progress("calibrate", None)
    assert bar.line(None, "12.0 s of log", 5.0) == "calibrate: 12.0 s of log (0:05 so far)"
    assert "ETA" not in bar.line(1.0, "", 65.0) and "100.0%" in bar.line(1.0, "", 65.0)
    assert bar.line(0.5, "", 3725.0).endswith("ETA 1:02:05 (1:02:05 so far)")


@pytest.mark.parametrize("stream", [io.StringIO(), None])
def test_off_a_terminal_it_writes_nothing(stream) -> None:
    clock = Clock()
    bar = Progress("simulate", stream, clock=clock)
    assert not bar.enabled
    clock.now = 100.0
    bar.update(0.5, "x")
    bar.done()
    assert stream is None or stream.getvalue() == ""


@pytest.fixture(scope="module")
def long_log(tmp_path_factory) -> Path:
    """Two minutes of a steady left turn on the project DBC, as a candump log."""
    import can

    from rollcan.gateway.config import default_config
    from tests.gateway.scenario import left_turn, synthesise

    path = tmp_path_factory.mktemp("progress") / "turn.log"
    with can.Logger(path) as writer:
        for msg in synthesise(default_config(), left_turn, 120.0):
            writer.on_message_received(msg)
    return path


def test_replay_reports_its_progress_on_a_terminal(tmp_path, long_log) -> None:
    from rollcan.offline.replay import replay

    with terminal() as (tty, screen):
        replay(long_log, tmp_path / "out", progress=tty)
        text = _screen(screen)
    reports = re.findall(r"replay: +(\d+\.\d)% [\d.,]+ s of log, [\d,]+ frames", text)
    assert reports, text
    assert all(0.0 < float(p) <= 100.0 for p in reports)
    assert "ETA" in text and text.endswith("\n")


def test_calibrate_reports_its_reading_on_a_terminal(long_log) -> None:
    """calibrate reads the whole log before it fits (or, on a steady turn, refuses)."""
    from rollcan.gateway.config import default_config
    from rollcan.offline.calibrate import CalibrationRefused, calibrate

    with terminal() as (tty, screen):
        with pytest.raises(CalibrationRefused):
            calibrate(long_log, default_config(), progress=tty)
        text = _screen(screen)
    reports = re.findall(r"calibrate: reading: +(\d+\.\d)% [\d.,]+ s of log", text)
    assert reports, text
    shares = [float(r) for r in reports]
    assert shares == sorted(shares) and shares[0] < 50.0 < shares[-1] <= 100.0, shares
    assert "ETA" in text and text.endswith("\n")


def test_simulate_reports_the_simulated_time_on_a_terminal() -> None:
    """Each report of the simulator says how much of the manoeuvre is done and what is
    left; a clock that ticks 0.1 s a call keeps the reports independent of the machine."""
    scenarios = pytest.importorskip("rollcan.sim.scenarios", reason="needs rollcan[sim]")

    clock = Clock()

    def ticking() -> float:
        clock.now += 0.1
        return clock.now

    man = scenarios.manoeuvre_for("straight")
    with terminal() as (tty, screen):
        # a report every 1,000 calls of the clock: a dozen lines, well within the pty's buffer
        bar = Progress("simulate straight", tty, interval=100.0, clock=ticking)
        scenarios.simulate(scenarios.Plant(scenarios.PlantConfig(vehicle=3)), man, progress=bar)
        bar.done()
        text = _screen(screen)
    reports = re.findall(r"simulate straight: +(\d+\.\d)% ([\d.]+) of 20 s", text)
    assert len(reports) >= 5, text
    done = [float(p) for p, _ in reports]
    assert min(done) < 20.0 and max(done) > 90.0
    assert all(abs(float(p) - 100.0 * float(t) / 20.0) < 0.6 for p, t in reports)
    assert "ETA" in text and text.endswith("\n")
