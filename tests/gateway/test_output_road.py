"""The road-tilt frame (ROLLCAN_ROAD) on the gateway's output: one a step, beside the state
and warning frames, with its own counter and CRC, and as J1939 with the other outputs."""

from __future__ import annotations

import dataclasses
import math
import re

import pytest
from crccheck.crc import Crc8SaeJ1850

from rollcan.gateway.config import config_from_dict, load_database
from rollcan.gateway.message_state import j1939_pgn
from rollcan.gateway.step import Gateway, run_frames
from rollcan.resources import project_dbc_path
from tests.gateway.scenario import left_turn, synthesise


@pytest.mark.parametrize("road_tilt", [False, True])
def test_every_step_sends_the_road_frame_with_its_states(project_config, road_tilt) -> None:
    """With [estimator] road_tilt off the frame goes out all the same: bank and grade 0
    and not valid, RollAngleAbs = RollAngle."""
    estimator = dataclasses.replace(project_config.estimator, road_tilt=road_tilt)
    config = dataclasses.replace(project_config, estimator=estimator)
    db = load_database(config.output.dbc)
    road = db.get_message_by_name("ROLLCAN_ROAD")
    # 3 s: the bank is read only after 1 s of steady driving (the steering ramps in for 1 s)
    frames = synthesise(config, left_turn, 3.0)
    results = list(run_frames(Gateway(config), frames))
    tilt = [(r.states.bank, r.states.grade_valid, r.states.bank_confounded) for r in results]
    if road_tilt:  # something to compare: a bank read, a grade valid, confounded steps
        assert max(abs(b) for b, _, _ in tilt) > 0.005
        assert any(g for _, g, _ in tilt) and any(c for _, _, c in tilt)
    else:
        assert not any(any(x) for x in tilt)
        assert all(r.states.phi_abs == r.states.phi for r in results)
    assert len(results) == 300
    for k, result in enumerate(results):
        ids = [f.arbitration_id for f in result.frames]
        assert ids == [928, 929, road.frame_id]
        frame = result.frames[2]
        assert not frame.is_extended_id and frame.timestamp == result.frames[0].timestamp
        assert frame.data[0] == Crc8SaeJ1850.calc(bytes(frame.data[1:]) + bytes([0xA2]))
        got = db.decode_message(road.frame_id, frame.data, decode_choices=False)
        assert got["ROLLCAN_ROAD_COUNTER"] == k % 16
        s = result.states
        for name, value in (("RoadBank", s.bank), ("RoadGrade", s.grade)):
            assert got[name] == pytest.approx(math.degrees(value), abs=0.005 + 1e-9)
        assert got["RollAngleAbs"] == pytest.approx(math.degrees(s.phi_abs), abs=0.005 + 1e-9)
        assert got["RoadBankValid"] == int(s.bank_valid)
        assert got["RoadGradeValid"] == int(s.grade_valid)
        assert got["RollAngleAbsValid"] == int(s.phi_valid)
        assert got["RoadBankConfounded"] == int(s.bank_confounded)


J1939 = {"source_address": 0x80, "priority": 6, "state_pgn": 0xFF10, "warning_pgn": 0xFF11}


def _road_as_29_bit(tmp_path, frame_id: int) -> dict[str, object]:
    """[output] keys of the project DBC with ROLLCAN_ROAD on 29-bit ID `frame_id`."""
    text = project_dbc_path().read_text()
    text = re.sub(r"\b930\b", str(frame_id | 0x80000000), text)  # BO_, CM_ and BA_ lines
    (tmp_path / "outputs.dbc").write_text(text)
    return {"dbc": "outputs.dbc", **J1939}


def test_j1939_road_frame_keeps_its_dbc_pgn_with_the_source_address_and_priority(
    tmp_path,
) -> None:
    output = _road_as_29_bit(tmp_path, 0x18FF1201)
    config = config_from_dict({"output": output}, "test", base_dir=tmp_path)
    frames = Gateway(config).step(0.0).frames
    assert [(f.is_extended_id, j1939_pgn(f.arbitration_id)) for f in frames] == [
        (True, 0xFF10),
        (True, 0xFF11),
        (True, 0xFF12),  # no road PGN key: the DBC ID's
    ]
    assert all(f.arbitration_id >> 26 == 6 and f.arbitration_id & 0xFF == 0x80 for f in frames)
    # The data ID stays the DBC message's (0x18FF1201 & 0xFF), as for the other outputs.
    road = frames[2]
    assert road.data[0] == Crc8SaeJ1850.calc(bytes(road.data[1:]) + bytes([0x01]))


def test_j1939_road_frame_on_an_11_bit_or_anothers_id_is_not_sent(tmp_path) -> None:
    """The project DBC's ROLLCAN_ROAD is 11-bit: as J1939 its ID's bits would make PGN 0
    (TSC1, a torque/speed request), so it is left out; so is a road frame on the state
    frame's PGN (it would be read as state frames)."""
    for output in (J1939, _road_as_29_bit(tmp_path, 0x18FF1001)):
        config = config_from_dict({"output": output}, "test", base_dir=tmp_path)
        gateway = Gateway(config)
        assert gateway.encoder.road is None
        frames = gateway.step(0.0).frames
        assert [j1939_pgn(f.arbitration_id) for f in frames] == [0xFF10, 0xFF11]
