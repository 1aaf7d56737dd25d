"""Written logs read back with python-can, decode with cantools, pass E2E checks, and carry
the truth through the sensor model."""

from __future__ import annotations

import math

import can
import numpy as np
import pytest

from rollcan.gateway.config import load_database, project_dbc_path
from rollcan.gateway.e2e import compute_crc, counter_ok, crc_function
from rollcan.sim.scenarios import generate
from rollcan.sim.sensors import SensorModel
from rollcan.sim.truth import read_truth_csv

DB = load_database(project_dbc_path())
CRC = crc_function("crc8_sae_j1850")
INPUTS = {"STEERING", "WHEEL_SPEEDS", "IMU_YAW_ACCEL", "IMU_ROLL"}


def _read(path) -> list[can.Message]:
    return list(can.LogReader(str(path)))


def _decoded(frames: list[can.Message]) -> dict[str, tuple[np.ndarray, dict[str, np.ndarray]]]:
    """Per message: timestamps and decoded physical signals."""
    rows: dict[str, list[tuple[float, dict]]] = {}
    for f in frames:
        msg = DB.get_message_by_frame_id(f.arbitration_id)
        decoded = msg.decode(f.data, decode_choices=False)
        rows.setdefault(msg.name, []).append((f.timestamp, decoded))
    return {
        name: (np.array([t for t, _ in r]), {k: np.array([d[k] for _, d in r]) for k in r[0][1]})
        for name, r in rows.items()
    }


@pytest.mark.parametrize("fmt", ["log", "asc", "blf"])
def test_log_reads_back_with_valid_crc_counters_and_clock(scenario_files, fmt: str) -> None:
    files = scenario_files("fishhook", fmt)
    frames = _read(files.log)
    names = {DB.get_message_by_frame_id(f.arbitration_id).name for f in frames}
    assert names == INPUTS
    counters: dict[int, int | None] = {}
    for f in frames:
        msg = DB.get_message_by_frame_id(f.arbitration_id)
        assert f.dlc == msg.length
        assert f.data[0] == compute_crc(f.data, 0, CRC, data_id=f.arbitration_id & 0xFF)
        counter = msg.decode(f.data)[f"{msg.name}_COUNTER"]
        assert counter_ok(counters.get(f.arbitration_id), counter)
        counters[f.arbitration_id] = counter
    stamps = np.array([f.timestamp for f in frames])
    assert stamps[0] == pytest.approx(0.0, abs=1e-6)
    assert np.all(np.diff(stamps) >= 0)
    t_end = read_truth_csv(files.truth)["t"][-1]
    assert stamps[-1] == pytest.approx(t_end, abs=0.011)


def test_formats_hold_the_same_frames(scenario_files) -> None:
    ref = _read(scenario_files("fishhook", "log").log)
    for fmt in ("asc", "blf"):
        other = _read(scenario_files("fishhook", fmt).log)
        assert len(other) == len(ref)
        assert all(a.data == b.data and a.arbitration_id == b.arbitration_id
                   for a, b in zip(ref, other, strict=True))  # fmt: skip
        dt = np.array([a.timestamp - b.timestamp for a, b in zip(ref, other, strict=True)])
        assert np.max(np.abs(dt)) < 2e-6


def test_periods_and_jitter(dlc_decoded) -> None:
    dec, _truth = dlc_decoded
    model = SensorModel()
    for name, period, phase in (
        ("STEERING", model.steer_period, model.steer_phase),
        ("IMU_YAW_ACCEL", model.imu_period, model.imu_phase),
        ("IMU_ROLL", model.imu_period, model.roll_phase),
        ("WHEEL_SPEEDS", model.wheel_period, model.wheel_phase),
    ):
        ts = dec[name][0]
        nominal = phase + period * np.arange(len(ts))
        err = ts - nominal
        assert np.max(np.abs(err)) <= model.jitter + 1e-6
        assert np.std(err[1:]) == pytest.approx(model.jitter / math.sqrt(3), rel=0.1)  # uniform


def _at(truth: dict[str, np.ndarray], key: str, t: np.ndarray) -> np.ndarray:
    return np.interp(t, truth["t"], truth[key])


@pytest.fixture(scope="module")
def dlc_decoded(scenario_files):
    """The double lane change (both ways, 80 deg at the handwheel), decoded, and its truth."""
    files = scenario_files("dlc")
    return _decoded(_read(files.log)), read_truth_csv(files.truth)


def _stats(err: np.ndarray) -> tuple[float, float]:
    return float(np.mean(err)), float(np.std(err))


def test_imu_signals_match_truth_through_the_sensor_model(dlc_decoded) -> None:
    dec, truth = dlc_decoded
    model = SensorModel()
    ts, sig = dec["IMU_YAW_ACCEL"]
    t = np.round(ts, 3)  # nominal sample time (jitter < 0.5 ms)
    yaw = np.degrees(_at(truth, "r", t) * np.cos(_at(truth, "phi", t)))
    bias, noise = _stats(sig["YawRate"] - yaw)
    assert bias == pytest.approx(model.yaw_bias, abs=0.02)
    assert noise == pytest.approx(model.yaw_noise, rel=0.1)
    bias, noise = _stats(sig["LatAccel"] - _at(truth, "ay_m", t))
    assert bias == pytest.approx(model.lat_bias, abs=0.01)
    assert noise == pytest.approx(model.lat_noise, rel=0.1)
    assert np.all(sig["YawRateValid"] == 1) and np.all(sig["LatAccelValid"] == 1)

    ts, sig = dec["IMU_ROLL"]
    t = np.round(ts, 3)
    bias, noise = _stats(sig["RollRate"] - np.degrees(_at(truth, "p", t)))
    assert bias == pytest.approx(model.roll_bias, abs=0.02)
    assert noise == pytest.approx(model.roll_noise, rel=0.1)


def test_steering_and_wheel_speeds_match_truth(dlc_decoded) -> None:
    dec, truth = dlc_decoded
    model = SensorModel()
    ts, sig = dec["STEERING"]
    t = np.round(ts, 3)
    hw = np.degrees(_at(truth, "delta_f", t)) * model.steering_ratio
    assert np.max(np.abs(sig["SteeringWheelAngle"] - hw)) <= 0.05 + 1e-9  # DBC step 0.1 deg
    assert np.max(np.abs(hw)) > 30.0  # deg: the test sees real steering

    ts, sig = dec["WHEEL_SPEEDS"]
    t = np.round(ts, 3)
    mean_wheels = np.mean([sig[f"WheelSpeed{w}"] for w in ("FL", "FR", "RL", "RR")], axis=0)
    err = mean_wheels / 3.6 - _at(truth, "vx", t)
    assert abs(np.mean(err)) < 0.05  # m/s: free-rolling wheels read v_x (slip < 0.3 %)
    # in a left turn the right (outer) wheels turn faster
    left = _at(truth, "r", t) > 0.1
    assert np.all(sig["WheelSpeedFR"][left] > sig["WheelSpeedFL"][left])


def test_same_seed_same_bytes_other_seed_other_bytes(tmp_path, scenario_files) -> None:
    for fmt in ("log", "asc", "blf"):
        first = scenario_files("rollover", fmt, seed=7).log.read_bytes()
        again = generate("rollover", tmp_path / f"again-{fmt}", seed=7, fmt=fmt).log.read_bytes()
        other = generate("rollover", tmp_path / f"other-{fmt}", seed=8, fmt=fmt).log.read_bytes()
        assert first == again
        assert first != other


def test_no_roll_rate_omits_imu_roll(tmp_path) -> None:
    files = generate("rollover", tmp_path, sensors=SensorModel(roll_rate=False))
    ids = {f.arbitration_id for f in _read(files.log)}
    assert DB.get_message_by_name("IMU_ROLL").frame_id not in ids
    assert DB.get_message_by_name("IMU_YAW_ACCEL").frame_id in ids


def test_production_profile_quantises_and_has_no_roll_gyro(tmp_path) -> None:
    """The production profile's frames carry the coarse steps and no IMU_ROLL message."""
    import cantools

    from rollcan.sim.sensors import PRODUCTION

    files = generate("dlc", tmp_path, seed=1, sensors=PRODUCTION)
    db = cantools.database.load_file(project_dbc_path())
    frames = list(can.LogReader(str(files.log)))
    names = {db.get_message_by_frame_id(f.arbitration_id).name for f in frames}
    assert "IMU_ROLL" not in names
    for message, signal, step in (
        ("STEERING", "SteeringWheelAngle", PRODUCTION.steer_step),
        ("IMU_YAW_ACCEL", "YawRate", PRODUCTION.yaw_step),
        ("IMU_YAW_ACCEL", "LatAccel", PRODUCTION.lat_step),
    ):
        frame_id = db.get_message_by_name(message).frame_id
        values = np.array(
            [
                db.decode_message(f.arbitration_id, f.data)[signal]
                for f in frames
                if f.arbitration_id == frame_id
            ]
        )
        dbc_step = db.get_message_by_name(message).get_signal_by_name(signal).scale
        # on the step's grid, to the DBC's own resolution
        assert np.max(np.abs(values / step - np.round(values / step))) * step <= dbc_step
        assert len(np.unique(values)) > 10
    wheels = [
        f.timestamp
        for f in frames
        if db.get_message_by_frame_id(f.arbitration_id).name == "WHEEL_SPEEDS"
    ]
    assert np.median(np.diff(wheels)) == pytest.approx(0.020, abs=0.001)
