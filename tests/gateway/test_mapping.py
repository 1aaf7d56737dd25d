"""The same motion, encoded by hand in two unlike DBCs, decodes to the same SI inputs.

The foreign DBC (examples/foreign_car) has big-endian, signed and unsigned-with-offset
signals, extended IDs, m/s instead of km/h, g instead of m/s^2, rad/s instead of deg/s,
a CRC-8 AUTOSAR and a handwheel angle counted clockwise. Frames are encoded here with
cantools from physical values worked out in the test, not through the mapping, so a
wrong sign or factor in the mapping would show.
"""

from __future__ import annotations

import math
from pathlib import Path

import can
import pytest

from rollcan.estimation.signals import ALL_INPUTS, Inputs
from rollcan.gateway import e2e
from rollcan.gateway.config import load_config, load_database
from rollcan.gateway.step import Gateway, run_frames

EXAMPLE = Path(__file__).parents[2] / "examples" / "foreign_car" / "rollcan.toml"
DEG = math.pi / 180.0
KMH = 1 / 3.6


def motion(t: float) -> Inputs:
    """A left-right weave with braking: every input changes sign or level over 2 s."""
    s = math.sin(2 * math.pi * 0.5 * t)
    v = 20.0 - 2.0 * t
    return Inputs(
        delta_f=0.04 * s,
        wheel_fl=v - 0.2 * s,
        wheel_fr=v + 0.2 * s,
        wheel_rl=v - 0.19 * s,
        wheel_rr=v + 0.19 * s,
        yaw_rate=0.25 * s,
        ay_m=5.0 * s,
        ax_m=-2.0,
        roll_rate=0.08 * math.cos(2 * math.pi * 0.5 * t),
        valid=ALL_INPUTS,
    )


def _frame(db, name: str, values: dict, t: float, crc=None) -> can.Message:
    msg = db.get_message_by_name(name)
    data = bytearray(msg.encode(values, strict=True))
    if crc is not None:
        signal, algorithm, data_id = crc
        byte = msg.get_signal_by_name(signal).start // 8
        data = e2e.apply_crc(data, byte, e2e.CRC_ALGORITHMS[algorithm], data_id)
    return can.Message(
        timestamp=t,
        arbitration_id=msg.frame_id,
        is_extended_id=msg.is_extended_frame,
        data=bytes(data),
    )


def project_frames(steering_ratio: float, duration: float) -> list[can.Message]:
    db = load_database(Path(__file__).parents[2] / "dbc" / "rollcan.dbc")
    frames = []
    for k in range(int(duration / 0.01)):
        t = k * 0.01
        m = motion(t)
        c = k % 16
        j1850 = "crc8_sae_j1850"
        frames.append(
            _frame(
                db,
                "STEERING",
                {
                    "STEERING_CRC": 0,
                    "STEERING_COUNTER": c,
                    "SteeringAngleValid": 1,
                    "SteeringWheelAngle": m.delta_f * steering_ratio / DEG,  # ccw +, deg
                },
                t,
                ("STEERING_CRC", j1850, 194),
            )
        )
        imu = {
            "IMU_YAW_ACCEL_CRC": 0,
            "IMU_YAW_ACCEL_COUNTER": c,
            "YawRateValid": 1,
            "LatAccelValid": 1,
            "LongAccelValid": 1,
            "YawRate": m.yaw_rate / DEG,
            "LatAccel": m.ay_m,
            "LongAccel": m.ax_m,
        }
        frames.append(_frame(db, "IMU_YAW_ACCEL", imu, t, ("IMU_YAW_ACCEL_CRC", j1850, 304 & 0xFF)))
        roll = {"IMU_ROLL_CRC": 0, "IMU_ROLL_COUNTER": c, "RollRateValid": 1}
        roll["RollRate"] = m.roll_rate / DEG
        frames.append(_frame(db, "IMU_ROLL", roll, t, ("IMU_ROLL_CRC", j1850, 305 & 0xFF)))
        if k % 2 == 0:
            wheels = {"WHEEL_SPEEDS_CRC": 0, "WHEEL_SPEEDS_COUNTER": (k // 2) % 16}
            for corner in ("FL", "FR", "RL", "RR"):
                wheels[f"WheelSpeed{corner}"] = getattr(m, f"wheel_{corner.lower()}") / KMH
            crc = ("WHEEL_SPEEDS_CRC", j1850, 416 & 0xFF)
            frames.append(_frame(db, "WHEEL_SPEEDS", wheels, t, crc))
    return frames


def foreign_frames(steering_ratio: float, duration: float) -> list[can.Message]:
    db = load_database(EXAMPLE.parent / "foreign.dbc")
    frames = []
    for k in range(int(duration / 0.01)):
        t = k * 0.01
        m = motion(t)
        sas = {
            "SAS_Angle": -m.delta_f * steering_ratio / DEG,  # clockwise +
            "SAS_Valid": 1,
            "SAS_Counter": k % 16,
            "SAS_CRC": 0,
        }
        frames.append(_frame(db, "SAS_Status", sas, t, ("SAS_CRC", "crc8_autosar", 0x2A)))
        imu = {
            "IMU_YawRate": m.yaw_rate,
            "IMU_AccelLat": m.ay_m / 9.81,
            "IMU_AccelLong": m.ax_m / 9.81,
            "IMU_Counter": k % 16,
            "IMU_Valid": 1,
            "IMU_Checksum": 0,
        }
        frames.append(_frame(db, "IMU_Motion", imu, t, ("IMU_Checksum", "crc8_sae_j1850", 0x80)))
        roll = {"IMU_RollRate": m.roll_rate / DEG, "IMU_RollRateValid": 1}
        frames.append(_frame(db, "IMU_RollRate", roll, t))
        if k % 2 == 0:
            corners = ("FL", "FR", "RL", "RR")
            wheels = {f"ESP_WhlSpd_{c}": getattr(m, f"wheel_{c.lower()}") for c in corners}
            frames.append(_frame(db, "ESP_WheelSpeeds", wheels, t))
    return frames


# Half an LSB of each encoding, summed: the two decodings may differ by this much.
TOLERANCE = {
    "delta_f": (0.1 / 16 + 0.0625 / 17.5) / 2 * DEG,  # handwheel LSB / each car's ratio
    "wheel_fl": (0.03125 * KMH + 0.01) / 2,
    "yaw_rate": (0.01 * DEG + 0.0001) / 2,
    "ay_m": (0.001 + 0.001 * 9.81) / 2,
    "ax_m": (0.001 + 0.001 * 9.81) / 2,
    "roll_rate": (0.01 + 0.01) / 2 * DEG,
}


def test_foreign_dbc_decodes_to_the_same_si_inputs(project_config) -> None:
    foreign_config = load_config(EXAMPLE)
    ratio = foreign_config.vehicle.steering_ratio
    assert ratio != project_config.vehicle.steering_ratio  # the ratio comes from each config
    # Both cars have the same motion; each sensor reports its handwheel by its own ratio.
    own_ratio = project_config.vehicle.steering_ratio
    own = run_frames(Gateway(project_config), project_frames(own_ratio, 2.0))
    other = run_frames(Gateway(foreign_config), foreign_frames(ratio, 2.0))
    compared = 0
    for a, b in zip(own, other, strict=True):
        if a.now < 0.05:
            continue  # the wheel message has not arrived yet in the first step
        assert a.inputs.valid == b.inputs.valid == ALL_INPUTS
        assert a.faults == b.faults == 0
        for name in ("delta_f", "wheel_fl", "wheel_fr", "wheel_rl", "wheel_rr"):
            tol = TOLERANCE.get(name, TOLERANCE["wheel_fl"]) * 1.01
            assert getattr(a.inputs, name) == pytest.approx(getattr(b.inputs, name), abs=tol)
        for name in ("yaw_rate", "ay_m", "ax_m", "roll_rate"):
            tol = TOLERANCE[name] * 1.01
            assert getattr(a.inputs, name) == pytest.approx(getattr(b.inputs, name), abs=tol)
        compared += 1
    assert compared > 190
    # And both are the motion itself, in SI, with the ISO 8855 signs (a left turn is +).
    truth = motion(1.0 - 0.01)
    assert b.inputs.delta_f == pytest.approx(motion(b.now).delta_f, abs=2 * TOLERANCE["delta_f"])
    assert truth.ax_m == pytest.approx(b.inputs.ax_m, abs=0.01)


def test_foreign_extended_ids_get_extended_filters() -> None:
    gw = Gateway(load_config(EXAMPLE))
    filters = {(f["can_id"], f["extended"]) for f in gw.can_filters()}
    assert filters == {(0x18FF00FE, True), (0x0CF02A80, True), (496, False), (688, False)}
    # An 11-bit frame with the low bits of an extended ID is not the extended message.
    gw.on_frame(can.Message(arbitration_id=0x0FE, is_extended_id=False, data=bytes(8)), 0.0)
    assert gw.counts.ignored == 1 and gw.counts.decoded == 0


def test_handwheel_sign_and_ratio(project_config) -> None:
    """A left turn of 0.05 rad road-wheel angle reads + from both sensors."""
    foreign_config = load_config(EXAMPLE)
    frames = foreign_frames(foreign_config.vehicle.steering_ratio, 0.3)
    last = list(run_frames(Gateway(foreign_config), frames))[-1]
    assert last.inputs.delta_f == pytest.approx(motion(last.now - 0.01).delta_f, abs=1e-3)
    assert motion(last.now - 0.01).delta_f > 0.0
    assert last.inputs.delta_f > 0.0
