"""The replay time rule (rollcan.gateway.log_time) on logs whose clock misbehaves."""

from __future__ import annotations

import itertools
import math

import can
import pytest
from hypothesis import given
from hypothesis import strategies as st

from rollcan.gateway.log_time import ANCHOR, RESTART, SAME, LogClock
from rollcan.gateway.step import Gateway, run_frames
from tests.gateway.scenario import left_turn, synthesise

P, G = 0.01, 1.0


def _frames(stamps) -> list[can.Message]:
    return [can.Message(timestamp=s, arbitration_id=0x123, data=b"\x00") for s in stamps]


def _arrivals(stamps) -> tuple[list[tuple[float, int]], LogClock]:
    clock = LogClock(P, G, position=lambda: "here")
    out = [(t, kind) for _, t, kind in clock.arrivals(_frames(stamps))]
    return out, clock


def test_a_clean_log_keeps_its_own_stamps() -> None:
    stamps = [0.5 + 0.003 * k for k in range(100)]
    out, clock = _arrivals(stamps)
    assert [t for t, _ in out] == stamps
    assert [k for _, k in out] == [ANCHOR] + [SAME] * 99
    assert clock.report.anomalies == [] and clock.report.offset == 0.0


def test_small_reorders_are_used_in_arrival_order_and_counted() -> None:
    out, clock = _arrivals([1.0, 1.005, 1.003, 1.006, 1.006])
    assert [t for t, _ in out] == [1.0, 1.005, 1.005, 1.006, 1.006]
    assert clock.report.reordered == 1 and clock.report.anomalies == []


def test_one_epoch_stamp_in_relative_time_is_an_outlier() -> None:
    out, clock = _arrivals([1.0, 1.01, 1_700_000_000.0, 1.02, 1.03])
    assert [t for t, _ in out] == [1.0, 1.01, 1.01, 1.02, 1.03]
    (anomaly,) = clock.report.anomalies
    assert anomaly["kind"] == "outlier" and anomaly["frame"] == 3
    assert anomaly["stamp"] == 1_700_000_000.0 and anomaly["position"] == "here"


def test_a_log_starting_with_an_epoch_stamp_starts_its_clock_at_the_next_frame() -> None:
    out, clock = _arrivals([1_700_000_000.0, 1.0, 1.01])
    assert out == [(1_700_000_000.0, ANCHOR), (1.0, RESTART), (1.01, SAME)]
    assert [a["kind"] for a in clock.report.anomalies] == ["start"]


def test_a_real_gap_restarts_and_is_not_stepped_through() -> None:
    out, clock = _arrivals([1.0, 1.01, 601.0, 601.01, 601.02])
    assert out[2] == (601.0, RESTART) and out[-1] == (601.02, SAME)
    assert [a["kind"] for a in clock.report.anomalies] == ["gap"]
    assert clock.report.restarts == 1


def test_the_clock_set_back_keeps_every_frame_in_arrival_order() -> None:
    stamps = [10.0 + 0.01 * k for k in range(50)] + [5.5 + 0.01 * k for k in range(50)]
    out, clock = _arrivals(stamps)
    times = [t for t, _ in out]
    assert all(b >= a for a, b in itertools.pairwise(times))  # never back
    assert times[-1] == pytest.approx(10.49 + 0.49, abs=1e-9)  # continued, not collapsed
    (anomaly,) = clock.report.anomalies
    assert anomaly["kind"] == "clock_back" and anomaly["jump"] == pytest.approx(-4.99)
    assert clock.report.offset == pytest.approx(4.99)


def test_a_step_back_shorter_than_the_gap_limit_is_a_clock_step_too() -> None:
    out, clock = _arrivals([2.0, 2.01, 1.5, 1.51])
    assert [t for t, _ in out] == [2.0, 2.01, 2.01, pytest.approx(2.02)]
    assert [a["kind"] for a in clock.report.anomalies] == ["clock_back"]


def test_non_finite_stamps_are_used_at_the_previous_time() -> None:
    out, clock = _arrivals([math.nan, 1.0, math.inf, 1.01, -math.inf])
    assert [t for t, _ in out] == [1.0, 1.0, 1.0, 1.01, 1.01]
    assert [a["kind"] for a in clock.report.anomalies] == ["not_finite"] * 3
    assert clock.report.anomalies[0]["stamp"] == "nan"


def test_a_log_ending_on_a_jump_still_uses_its_last_frame() -> None:
    out, clock = _arrivals([1.0, 1.01, 900.0])
    assert out[-1] == (900.0, RESTART)
    out, clock = _arrivals([10.0, 10.01, 2.0])
    assert out[-1] == (10.01, SAME) and clock.report.anomalies[0]["kind"] == "clock_back"


@given(
    st.lists(
        st.one_of(
            st.floats(-1e10, 1e10),
            st.floats(0.0, 5.0),
            st.sampled_from([math.nan, math.inf, 1.7e9]),
        ),
        min_size=1,
        max_size=80,
    )
)
def test_replay_time_never_goes_back_nor_jumps_more_than_the_gap(stamps) -> None:
    """Any stamps: every frame used once, times monotonic, steps bounded by G / P."""
    out, _clock = _arrivals(stamps)
    assert len(out) == len(stamps)
    times = [t for t, _ in out]
    assert all(math.isfinite(t) for t in times)
    for (a, _), (b, kind) in itertools.pairwise(out):
        if kind == SAME:
            assert a <= b <= a + G
    stepped = sum(b - a for (a, _), (b, kind) in itertools.pairwise(out) if kind == SAME)
    assert stepped <= G * len(stamps)


def test_run_frames_steps_a_log_with_an_epoch_line_in_bounded_time(project_config) -> None:
    """The whole chain: a left turn with one epoch-stamped frame in the middle."""
    frames = synthesise(project_config, left_turn, 3.0)
    clean = list(run_frames(Gateway(project_config), frames))
    frames[len(frames) // 2].timestamp = 1_700_000_000.0
    clock = LogClock(project_config.period, 1.0)
    results = list(run_frames(Gateway(project_config), frames, clock=clock))
    assert len(results) == len(clean)  # not 1.7e11 steps towards the stamp
    assert [a["kind"] for a in clock.report.anomalies] == ["outlier"]
    assert results[-1].states.phi == pytest.approx(clean[-1].states.phi, abs=1e-4)
