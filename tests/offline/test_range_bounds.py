"""A raw value at its signal's DBC bound is in range on both replay paths.

raw * scale in binary is not the decimal bound the DBC writes: raw 32767 at scale 0.1 is
3276.7000000000003 > 3276.7, and raw 307 is 30.700000000000003 > 30.7. Both were rejected
as `range`, frame by frame and in columns. The range check allows half a scale step
(rollcan.gateway.signal_range.decoded_range): the bound's own raw passes, the next raw
(308: 30.8) is still out of range.
"""

from __future__ import annotations

import json
from pathlib import Path

import can
import pytest

from rollcan.estimation.signals import Input, Inputs
from rollcan.gateway.checksums import bind
from rollcan.gateway.config import (
    checksum_field,
    config_from_dict,
    load_database,
    project_mapping_tables,
)
from rollcan.gateway.input_frame_encoder import InputFrameEncoder
from rollcan.gateway.receive_rules import block_problem
from rollcan.gateway.signal_range import decoded_range
from rollcan.gateway.step import Gateway
from rollcan.offline.replay import replay
from rollcan.resources import project_dbc_path
from rollcan.sim.canlog import write_log

IMU = "IMU_YAW_ACCEL"
YAW_RAWS = [32767, -32768, 0, 32767, 10]  # x 0.1: the bounds 3276.7 and -3276.8
AY_RAWS = [307, -307, 0, 308, -308, 5]  # x 0.1 m/s^2, in [-30.7, 30.7]: 308 is beyond
STEPS = 300


def _dbc(folder: Path) -> Path:
    """The project DBC with the IMU's yaw rate and lateral acceleration at scale 0.1."""
    text = project_dbc_path().read_text()
    changes = {
        ' YawRate : 16|16@1- (0.01,0) [-327.68|327.67] "deg/s"': (
            ' YawRate : 16|16@1- (0.1,0) [-3276.8|3276.7] ""'
        ),
        " LatAccel : 32|16@1- (0.001,0) [-32.768|32.767]": (
            " LatAccel : 32|16@1- (0.1,0) [-30.7|30.7]"
        ),
    }
    for old, new in changes.items():
        assert text.count(old) == 1
        text = text.replace(old, new)
    path = folder / "scale.dbc"
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def case(tmp_path_factory):
    """(config, log): 3 s of a straight drive at 20 m/s whose IMU frames walk through the
    raws above, every checksum and counter right, as a candump log."""
    folder = tmp_path_factory.mktemp("range-bounds")
    tables = project_mapping_tables()
    tables["yaw_rate"] = {**tables["yaw_rate"], "unit": "", "scale": 1e-4}  # 0.33 rad/s at most
    config = config_from_dict(
        {"dbc": str(_dbc(folder)), "inputs": tables}, "range.toml", base_dir=folder
    )
    db = load_database(config.dbc)
    encoder = InputFrameEncoder(db, config.inputs)
    imu = db.get_message_by_name(IMU)
    crc = bind(
        "crc8_sae_j1850", imu.frame_id, checksum_field(imu, f"{IMU}_CRC"), imu.frame_id & 0xFF
    )
    inputs = Inputs(wheel_fl=20.0, wheel_fr=20.0, wheel_rl=20.0, wheel_rr=20.0, roll_rate=0.0)
    inputs.valid = Input(0x1FF)
    frames: list[can.Message] = []
    for k in range(STEPS):
        now = 0.01 * k
        frames += [encoder.encode(inputs, now, name) for name in ("STEERING", "IMU_ROLL")]
        if k % 2 == 0:
            frames.append(encoder.encode(inputs, now, "WHEEL_SPEEDS"))
        raw = {s.name: 0 for s in imu.signals}
        raw.update(YawRate=YAW_RAWS[k % len(YAW_RAWS)], LatAccel=AY_RAWS[k % len(AY_RAWS)])
        raw.update(YawRateValid=1, LatAccelValid=1, LongAccelValid=1)
        raw[f"{IMU}_COUNTER"] = k % 16
        data = crc.apply(imu.encode(raw, scaling=False, strict=False), k % 16)
        frames.append(
            can.Message(timestamp=now, arbitration_id=imu.frame_id, is_extended_id=False, data=data)
        )
    log = folder / "bounds.log"
    write_log(log, frames)
    return config, log


def test_the_bounds_are_what_the_dbc_gives_widened_by_half_a_step(case) -> None:
    config, _ = case
    imu = load_database(config.dbc).get_message_by_name(IMU)
    yaw, ay = imu.get_signal_by_name("YawRate"), imu.get_signal_by_name("LatAccel")
    assert 32767 * yaw.scale > yaw.maximum and 307 * ay.scale > ay.maximum  # the rounding
    assert decoded_range(yaw) == pytest.approx((-3276.85, 3276.75))
    assert decoded_range(ay) == pytest.approx((-30.75, 30.75))


@pytest.mark.parametrize("columnar", [False, True], ids=["per-frame", "columnar"])
def test_a_raw_at_its_bound_is_in_range_and_one_beyond_is_not(case, tmp_path, columnar) -> None:
    config, log = case
    state = next(s for s in Gateway(config).decoder.states if s.name == IMU)
    assert block_problem(state) is None  # so the columnar run takes the IMU in columns
    replay(log, tmp_path, config, progress=None, columnar=columnar)
    summary = json.loads((tmp_path / "summary.json").read_text())
    beyond = sum(1 for k in range(STEPS) if abs(AY_RAWS[k % len(AY_RAWS)]) == 308)
    assert summary["frames_rejected"] == {}
    assert summary["decoded_by_message"][IMU] == STEPS
    assert summary["signals_rejected"] == {"ay_m:range": beyond}
