"""The shared step: offline run_frames over synthesised logs, faults in the warning frame."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from rollcan.estimation.signals import Estimator, Input, States
from rollcan.gateway import e2e
from rollcan.gateway.step import Gateway, run_frames
from tests.gateway.scenario import decode_outputs, left_turn, synthesise


def _warnings(config, results):
    frames = [f for r in results for f in r.frames]
    return [d for d in decode_outputs(config, frames) if d["_name"] == "ROLLCAN_WARNING"]


@pytest.mark.parametrize(
    ("primary", "with_gyro", "without_gyro"),
    [("rollcan", Estimator.E5, Estimator.E5), ("paper", Estimator.E2, Estimator.E4)],
)
def test_stale_roll_rate_switches_to_open_loop_and_recovers(
    project_config, primary, with_gyro, without_gyro
) -> None:
    """IMU_ROLL silent from 2.0 s to 3.0 s: FaultRollRate set meanwhile, the primary roll
    from the estimator that needs no roll rate (the paper's policy: E4, then E2 again)."""
    project_config = replace(
        project_config, estimator=replace(project_config.estimator, primary=primary)
    )
    gap = (2.0, 3.0)
    frames = synthesise(
        project_config,
        left_turn,
        4.0,
        drop=lambda name, t: name == "IMU_ROLL" and gap[0] <= t < gap[1],
    )
    results = list(run_frames(Gateway(project_config), frames))
    warnings = _warnings(project_config, results)
    assert len(warnings) == len(results)
    timeout = next(m.timeout for m in project_config.inputs if m.name == "roll_rate")

    def at(t: float) -> dict:
        return warnings[round(t / 0.01)]

    before, during, after = at(1.9), at(2.5), at(3.9)
    assert before["PrimaryRollSource"] == with_gyro and before["FaultRollRate"] == 0
    assert during["PrimaryRollSource"] == without_gyro and during["FaultRollRate"] == 1
    assert after["PrimaryRollSource"] == with_gyro and after["FaultRollRate"] == 0
    # Only the roll rate is flagged, and exactly while it is older than its timeout.
    flagged = [w["_t"] for w in warnings if w["FaultRollRate"]]
    assert flagged[0] == pytest.approx(gap[0] - 0.01 + timeout, abs=0.011)
    assert flagged[-1] == pytest.approx(gap[1] - 0.01, abs=0.011)
    others = [k for k in warnings[0] if k.startswith("Fault") and k != "FaultRollRate"]
    assert all(w[k] == 0 for w in warnings[10:] for k in others)
    gw_counts = results[-1]
    assert gw_counts.faults == 0


def test_replay_is_deterministic(project_config) -> None:
    frames = synthesise(project_config, left_turn, 1.5)
    one = [bytes(f.data) for r in run_frames(Gateway(project_config), frames) for f in r.frames]
    two = [bytes(f.data) for r in run_frames(Gateway(project_config), frames) for f in r.frames]
    # Steps at 0.00 .. 1.49 s, three frames each: ROLLCAN_STATE, ROLLCAN_WARNING, ROLLCAN_ROAD.
    assert one == two and len(one) == 3 * 150


def test_step_times_follow_the_log(project_config) -> None:
    frames = synthesise(project_config, left_turn, 1.0, t0=1234.5)
    results = list(run_frames(Gateway(project_config), frames, rate_hz=50.0))
    times = [r.now for r in results]
    assert times[0] == 1234.5
    assert times[-1] >= frames[-1].timestamp
    assert all(t == pytest.approx(1234.5 + k * 0.02, abs=1e-9) for k, t in enumerate(times))
    assert all(r.dt == pytest.approx(0.02) for r in results)


def test_left_turn_rolls_positive_in_the_state_frame(project_config) -> None:
    frames = synthesise(project_config, left_turn, 3.0)
    last = list(run_frames(Gateway(project_config), frames))[-1]
    state, _ = decode_outputs(project_config, last.frames)
    assert last.states.phi > 0.0 and state["RollAngle"] > 0.5  # deg, outward in a left turn
    assert state["RollAngle"] == pytest.approx(math.degrees(last.states.phi), abs=0.005)
    assert state["LongVelocity"] == pytest.approx(last.states.vx, abs=0.05)
    assert state["RollAngleValid"] == 1


class _Fixed:
    """A bank that returns one fixed States: for testing the encoder's edge cases only."""

    def __init__(self, states: States) -> None:
        self.states = states

    def step(self, inputs, dt):
        return self.states

    def reset(self) -> None:
        pass


def test_output_frames_carry_counter_and_crc(project_config) -> None:
    frames = synthesise(project_config, left_turn, 0.5)
    results = list(run_frames(Gateway(project_config), frames))
    for name, frame_id in (("ROLLCAN_STATE", 928), ("ROLLCAN_WARNING", 929)):
        out = [f for r in results for f in r.frames if f.arbitration_id == frame_id]
        decoded = [d for d in decode_outputs(project_config, out) if d["_name"] == name]
        counters = [d[f"{name}_COUNTER"] for d in decoded]
        assert counters == [k % 16 for k in range(len(out))]
        crc = e2e.CRC_ALGORITHMS["crc8_sae_j1850"]
        for f in out:
            assert f.data[0] == e2e.compute_crc(f.data, 0, crc, frame_id & 0xFF)


def test_out_of_range_and_not_finite_outputs_are_clipped_and_counted(project_config) -> None:
    states = States(phi=math.radians(60.0), p=math.nan, phi_valid=True, p_valid=True)
    states.rollover_index = -9.0
    gw = Gateway(project_config, bank=_Fixed(states))
    result = gw.step(0.0)
    state, warning = decode_outputs(project_config, result.frames)
    assert state["RollAngle"] == pytest.approx(40.95) and state["RollAngleValid"] == 1
    assert state["RollRate"] == 0.0 and state["RollRateValid"] == 0
    assert warning["RolloverIndex"] == pytest.approx(-2.56)
    assert warning["TimeToRollover"] == pytest.approx(5.1)  # inf: "not predicted"
    assert gw.counts.clipped == {"RollAngle": 1, "RolloverIndex": 1}
    assert gw.counts.not_finite_out == {"RollRate": 1}
    # Nothing mapped arrived: every input is stale and flagged, the bus is not.
    assert result.faults == Input(511)
    assert all(warning[k] == 1 for k in warning if k.startswith("Fault") and k != "FaultBus")
    assert warning["FaultBus"] == 0


def test_bus_fault_flag_stays_until_sent(project_config) -> None:
    gw = Gateway(project_config, bank=_Fixed(States()))
    gw.mark_bus_fault()
    first = gw.step(0.0)
    assert first.bus_fault
    assert gw.step(0.01).bus_fault  # not cleared: nobody confirmed it went out
    second = gw.step(0.02)
    gw.mark_bus_fault()  # a new fault after `second` was encoded
    gw.clear_bus_fault(second)
    assert gw.step(0.03).bus_fault
    third = gw.step(0.04)
    gw.clear_bus_fault(third)
    last = gw.step(0.05)
    assert not last.bus_fault
    assert decode_outputs(project_config, last.frames)[1]["FaultBus"] == 0


def test_health_line_has_rates_rejections_and_stale_inputs(project_config) -> None:
    from rollcan.gateway.counts import Counts, summary

    frames = synthesise(
        project_config, left_turn, 1.0, drop=lambda name, t: name == "IMU_ROLL" and t > 0.5
    )
    bad = next(f for f in frames if f.arbitration_id == 304 and f.timestamp > 0.2)
    bad.data = bytearray(bad.data)
    bad.data[0] ^= 0xFF  # its CRC; the next frame's counter steps over it, no fault
    gw = Gateway(project_config)
    list(run_frames(gw, frames))
    line = summary(gw.counts, Counts(), 1.0, gw.stale_inputs())
    assert "steps 100.0/s" in line
    # IMU_YAW_ACCEL: 100 frames a second less the one with the bad CRC.
    assert "IMU_ROLL=51/s,IMU_YAW_ACCEL=99/s,STEERING=100/s,WHEEL_SPEEDS=50/s" in line
    assert "rejected crc=1 " in line and "counter_jumps 0 " in line
    assert line.endswith("stale roll_rate")
