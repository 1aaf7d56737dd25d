"""Online adaptation of the 1-DOF roll model: bias-compensated least squares on the
band-limited eq. (6), its gates, its choice, its state."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rollcan.estimation import ALL_INPUTS, EstimatorBank, EstimatorConfig, Inputs, States
from rollcan.estimation.adaptation import (
    DATA_SHEET_TOLERANCE,
    KINEMATICS,
    NOISY_ACCELEROMETER,
    STUCK_GYRO,
    RollAdaptation,
    RollEstimate,
    choose,
    roll_parameters,
)
from rollcan.estimation.roll_1dof import OpenLoopRoll
from rollcan.estimation.rollover import RolloverMonitor, loaded_vehicle
from rollcan.vehicle import G, RollCoefficients, VehicleParams

DT = 0.01
TRUE = RollCoefficients(d_r1=2.8, c_r1=9.0, c_r2=260.0)
CONFIG = EstimatorConfig()


SUB = 10
"""The model runs at DT / SUB; the sensors sample it every DT, both at the same instant."""


def drive(seconds: float, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """a_y,m (m/s^2) of a sum of sines and the roll rate the `TRUE` model gives, with the
    configured sensor noise and biases added: (a_y,m, p_m, p)."""
    ay_m, p_m, p, _ = drive_with_roll(seconds, seed)
    return ay_m, p_m, p


def drive_with_roll(
    seconds: float, seed: int = 0, true: RollCoefficients = TRUE
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """`drive`, and the roll angle (rad) of the `true` model: (a_y,m, p_m, p, phi)."""
    n = round(seconds / DT)
    t = np.arange(n * SUB) * DT / SUB
    waves = ((1.5, 0.2, 0), (1.0, 0.55, 1), (0.6, 1.1, 2))
    fine = sum(a * np.sin(2 * np.pi * f * t + ph) for a, f, ph in waves)
    model = OpenLoopRoll(true)
    p, phi = np.empty(n), np.empty(n)
    for k in range(n * SUB):
        if k % SUB == 0:
            phi[k // SUB], p[k // SUB] = model.x
        model.step(float(fine[k]), DT / SUB)
    ay = fine[::SUB]
    rng = np.random.default_rng(seed)
    ay_m = ay + 0.05 + rng.normal(0.0, CONFIG.sigma_ay, n)
    p_m = p + math.radians(0.2) + rng.normal(0.0, CONFIG.sigma_roll_rate, n)
    return ay_m, p_m, p, phi


def test_it_finds_the_roll_model_through_noise_and_biases():
    ay_m, p_m, _ = drive(120.0)
    start = RollCoefficients(d_r1=2.2, c_r1=12.0, c_r2=200.0)  # a data sheet 25 % off
    adaptation = RollAdaptation(start, CONFIG)
    for a, p in zip(ay_m, p_m, strict=True):
        adaptation.step(float(a), float(p), DT)
    estimate = adaptation.estimate()
    gain, w_n, zeta = roll_parameters(TRUE)
    assert estimate.gain == pytest.approx(gain, rel=0.02)
    assert estimate.w_n == pytest.approx(w_n, rel=0.03)
    assert estimate.zeta == pytest.approx(zeta, rel=0.08)
    assert all(0 < r < 0.05 for r in estimate.rel_std)


def test_without_noise_compensation_least_squares_is_biased():
    """What the compensation is for: the same sums solved plainly read a slow, light roll."""
    ay_m, p_m, _ = drive(120.0)
    adaptation = RollAdaptation(TRUE, CONFIG)
    for a, p in zip(ay_m, p_m, strict=True):
        adaptation.step(float(a), float(p), DT)
    s = adaptation.sums
    R = np.array([[s[0], s[1], s[2]], [s[1], s[3], s[4]], [s[2], s[4], s[5]]])
    _, c2, _ = np.linalg.solve(R, np.array(s[6:9]))
    assert math.sqrt(c2) < 0.9 * math.sqrt(TRUE.c_r2)
    assert adaptation.estimate().w_n == pytest.approx(math.sqrt(TRUE.c_r2), rel=0.03)


@pytest.mark.parametrize(
    ("fault", "reason"),
    [("stuck", STUCK_GYRO), ("noisy", NOISY_ACCELEROMETER), ("kinematics", KINEMATICS)],
)
def test_a_faulty_sensor_freezes_it_and_says_why(fault, reason):
    ay_m, p_m, _ = drive(60.0)
    adaptation = RollAdaptation(TRUE, CONFIG)
    for a, p in zip(ay_m[:3000], p_m[:3000], strict=True):
        adaptation.step(float(a), float(p), DT)
    rng = np.random.default_rng(5)
    reasons, learnt = [], None
    for k in range(3000, 6000):
        if k == 3100:  # a second into the fault: seen by now
            learnt = list(adaptation.sums)
        a, p = float(ay_m[k]), float(p_m[k])
        if fault == "stuck":
            p = float(p_m[3000])
        elif fault == "noisy":
            a += rng.normal(0.0, 9 * CONFIG.sigma_ay)
        adaptation.step(a, p, DT, kinematics_ok=fault != "kinematics")
        reasons.append(adaptation.frozen)
    # seen within a second, then frozen throughout (a few steps may say why otherwise: a
    # noisy sample beyond the linear range restarts the filters), nothing more learnt
    seen = reasons[100:]
    assert sum(r == reason for r in seen) > 0.95 * len(seen)
    assert all(r is not None for r in seen)
    assert adaptation.fault == reason
    assert adaptation.sums == learnt


def test_only_the_linear_range_with_both_sensors_is_learnt_from():
    adaptation = RollAdaptation(TRUE, CONFIG)
    adaptation.step(6.0, 0.0, DT)
    assert adaptation.frozen == "beyond the linear range"
    adaptation.step(1.0, None, DT)
    assert adaptation.frozen == "no roll-rate sensor"
    for _ in range(1000):  # straight: nothing moves
        adaptation.step(0.0 + 0.05, 0.0035, DT)
    assert adaptation.frozen == "too little excitation"
    assert adaptation.weight == 0.0 and adaptation.estimate() is None


def _estimate(scale: tuple[float, float, float], rel: float = 0.01) -> RollEstimate:
    gain, w_n, zeta = roll_parameters(TRUE)
    return RollEstimate(gain * scale[0], w_n * scale[1], zeta * scale[2], (rel, rel, rel))


def test_the_adapted_model_is_used_where_it_is_known_better_or_the_file_is_refuted():
    data_sheet = (0.3, 0.3, 0.5)
    calibrated = (0.05, 0.05, 0.05)
    close = _estimate((1.02, 0.97, 1.03))
    # beats a data sheet everywhere; beats a calibration only on K (the regression's own
    # model error on w_n and zeta is larger than a calibration's)
    assert choose(TRUE, data_sheet, close).adapted == (True, True, True)
    assert choose(TRUE, calibrated, close).adapted == (True, False, False)
    # a load: the calibration is refuted, every parameter is taken from the adaptation
    loaded = choose(TRUE, calibrated, _estimate((1.9, 0.6, 0.7)))
    assert loaded.adapted == (True, True, True)
    assert roll_parameters(loaded.coefficients)[0] == pytest.approx(1.9 * roll_parameters(TRUE)[0])
    # outside the plausible band: nothing is taken
    assert choose(TRUE, data_sheet, _estimate((3.0, 1.0, 1.0))).adapted == (False, False, False)
    assert choose(TRUE, data_sheet, None).coefficients == TRUE


def turning(a: float, p: float, phi: float) -> Inputs:
    """The bank's inputs at 20 m/s with lateral specific force `a`, roll rate `p` and roll
    `phi` on a level road: yaw rate and wheels agree with the kinematics,
    r v_x = a - g sin(phi) (rollcan checks the yaw gyro against the wheels, and takes a
    disagreement of a_y,m with r v_x for the road's bank)."""
    r = (float(a) - G * math.sin(phi)) / 20.0
    half = r * VehicleParams().track / 2.0
    return Inputs(
        wheel_fl=20 - half,
        wheel_fr=20 + half,
        wheel_rl=20 - half,
        wheel_rr=20 + half,
        ay_m=float(a),
        roll_rate=float(p),
        yaw_rate=r,
        valid=ALL_INPUTS,
    )


def test_the_bank_switches_to_the_adapted_model_and_keeps_it_across_a_restart():
    # a calibration that is 16 % off in gain: refuted by what the drive shows
    vehicle = VehicleParams(roll=RollCoefficients(d_r1=2.0, c_r1=12.0, c_r2=220.0))
    ay_m, p_m, _, phi = drive_with_roll(120.0)
    bank = EstimatorBank(vehicle, CONFIG)
    for a, p, f in zip(ay_m, p_m, phi, strict=True):
        s = bank.step(turning(a, p, f), DT)
    assert s.roll_adapted and not s.adaptation_fault
    gain = roll_parameters(bank.e5.coefficients)[0]
    assert gain == pytest.approx(roll_parameters(TRUE)[0], rel=0.02)
    state = bank.adaptation_state()
    assert state["gyro_bias"] == pytest.approx(math.radians(0.2), abs=math.radians(0.05))
    fresh = EstimatorBank(vehicle, CONFIG)
    fresh.restore_adaptation(state)
    assert fresh.roll_choice.adapted == (True, True, True)
    # the same estimate, its evidence carried over at a share of its weight: a new drive
    learnt, carried = bank.adaptation.estimate(), fresh.adaptation.estimate()
    wider = CONFIG.adapt_carry_over**-0.5
    assert (carried.gain, carried.w_n, carried.zeta) == pytest.approx(
        (learnt.gain, learnt.w_n, learnt.zeta), rel=1e-9
    )
    assert carried.rel_std == pytest.approx(tuple(wider * r for r in learnt.rel_std), rel=1e-9)
    assert roll_parameters(fresh.e5.coefficients)[0] == pytest.approx(gain, rel=0.005)
    with pytest.raises(ValueError):
        fresh.restore_adaptation({"gyro_bias": "x"})


def test_reset_restarts_the_estimators_and_keeps_what_was_learnt():
    """bank.reset() (a stall longer than max_dt) is a fresh bank given what was learnt."""
    vehicle = VehicleParams(roll=RollCoefficients(d_r1=2.0, c_r1=12.0, c_r2=220.0))
    ay_m, p_m, _, phi = drive_with_roll(60.0)

    bank = EstimatorBank(vehicle, CONFIG)
    for a, p, f in zip(ay_m, p_m, phi, strict=True):
        bank.step(turning(a, p, f), DT)
    learnt, choice = bank.adaptation_state(), bank.roll_choice
    assert any(choice.adapted) and bank.last.e5_phi != 0.0
    bank.reset()
    assert bank.last == States()  # the step state is gone
    assert bank.adaptation_state() == learnt and bank.roll_choice.adapted == choice.adapted
    fresh = EstimatorBank(vehicle, CONFIG)
    fresh.restore_adaptation(learnt, new_drive=False)  # the same drive: all of it counts
    assert fresh.roll_choice == bank.roll_choice  # chosen on what was learnt up to the reset
    for a, p, f in zip(ay_m[:500], p_m[:500], phi[:500], strict=True):
        assert bank.step(turning(a, p, f), DT) == fresh.step(turning(a, p, f), DT)


def _phi_lift(bank: EstimatorBank, load_ratio: float) -> float:
    """The roll at lift of `bank`'s vehicle file with its roll model in use, loaded by
    `load_ratio` (1: the CG where the file has it)."""
    vehicle = loaded_vehicle(bank.vehicle, bank.e5.coefficients, load_ratio)
    return RolloverMonitor(vehicle, CONFIG).phi_lift


def test_a_data_sheet_that_is_off_is_corrected_without_raising_the_cg():
    """A data sheet 20 % soft in roll stiffness: the gain learnt differs from it from the
    first drive on, which is the file's error, not a load; a gain learnt after a later
    standstill (a restart from the state file) above that one is a load."""
    sheet = VehicleParams(k_phi=0.8 * VehicleParams().k_phi)
    assert sheet.roll is None  # no calibration: its gain is a guess
    ay_m, p_m, _, phi = drive_with_roll(120.0)
    bank = EstimatorBank(sheet, CONFIG)
    for a, p, f in zip(ay_m, p_m, phi, strict=True):
        bank.step(turning(a, p, f), DT)
    gain = roll_parameters(bank.e5.coefficients)[0]
    assert gain == pytest.approx(roll_parameters(TRUE)[0], rel=0.03)
    assert gain / sheet.roll_coefficients().roll_gain == pytest.approx(0.84, abs=0.03)
    assert bank.unloaded.gain == pytest.approx(gain, rel=0.03)
    assert bank.rollover.phi_lift == pytest.approx(_phi_lift(bank, 1.0))  # CG not raised

    # then a roof load, put on at a standstill: 1.5 times the roll moment per g
    state = bank.adaptation_state()
    loaded = RollCoefficients(d_r1=TRUE.d_r1 * 1.5 * 0.6, c_r1=TRUE.c_r1, c_r2=TRUE.c_r2 * 0.6)
    ay_m, p_m, _, phi = drive_with_roll(40.0, seed=1, true=loaded)
    after = EstimatorBank(sheet, CONFIG)
    after.restore_adaptation(state)
    for a, p, f in zip(ay_m, p_m, phi, strict=True):
        after.step(turning(a, p, f), DT)
    ratio = roll_parameters(after.e5.coefficients)[0] / state["unloaded_gain"]
    # the unloaded car's evidence, carried over, is dropped once this drive shows another
    # car (kept, it pulled the gain to 1.30 after these 40 s, 1.45 after 120 s)
    assert ratio == pytest.approx(1.5, rel=0.02)
    assert after.unloaded.gain == state["unloaded_gain"]
    assert after.rollover.phi_lift == pytest.approx(_phi_lift(after, ratio))
    assert after.rollover.phi_lift < 0.9 * _phi_lift(after, 1.0)  # the CG raised


def test_a_calibration_stands_for_the_car_unloaded():
    calibrated = VehicleParams(roll=TRUE)
    bank = EstimatorBank(calibrated, CONFIG)
    assert bank.unloaded.gain == pytest.approx(roll_parameters(TRUE)[0])
    assert "unloaded_gain" in bank.adaptation_state()
    with pytest.raises(ValueError, match="unloaded_gain"):
        bank.restore_adaptation({**bank.adaptation_state(), "unloaded_gain": 10.0})


def test_the_same_car_after_a_standstill_keeps_what_it_carried_over():
    sheet = VehicleParams(k_phi=0.8 * VehicleParams().k_phi)
    first = EstimatorBank(sheet, CONFIG)
    ay_m, p_m, _, phi = drive_with_roll(120.0)
    for a, p, f in zip(ay_m, p_m, phi, strict=True):
        first.step(turning(a, p, f), DT)
    ay_m, p_m, _, phi = drive_with_roll(40.0, seed=1)
    after, fresh = EstimatorBank(sheet, CONFIG), EstimatorBank(sheet, CONFIG)
    after.restore_adaptation(first.adaptation_state())
    for a, p, f in zip(ay_m, p_m, phi, strict=True):
        after.step(turning(a, p, f), DT)
        fresh.step(turning(a, p, f), DT)
    kept, alone = after.adaptation.estimate(), fresh.adaptation.estimate()
    assert kept.gain == pytest.approx(roll_parameters(TRUE)[0], rel=0.02)
    assert kept.rel_std[0] < alone.rel_std[0]
    # the earlier drive still counts: its share, decayed over this drive's 40 s
    carried = CONFIG.adapt_carry_over * first.adaptation.weight
    assert after.adaptation.weight - fresh.adaptation.weight > 0.5 * carried


def test_a_car_first_learnt_far_above_its_data_sheet_is_taken_as_loaded():
    """With no drive of the car unloaded on record, a learnt gain more than
    DATA_SHEET_TOLERANCE times the data sheet's is a load on the data sheet's car."""
    sheet = VehicleParams(k_phi=1.8 * VehicleParams().k_phi)
    sheet_gain = sheet.roll_coefficients().roll_gain
    ay_m, p_m, _, phi = drive_with_roll(120.0)
    bank = EstimatorBank(sheet, CONFIG)
    for a, p, f in zip(ay_m, p_m, phi, strict=True):
        bank.step(turning(a, p, f), DT)
    ratio = roll_parameters(bank.e5.coefficients)[0] / sheet_gain
    assert ratio > DATA_SHEET_TOLERANCE
    assert bank.unloaded.gain == sheet_gain and bank.unloaded.assumed
    assert bank.rollover.phi_lift == pytest.approx(_phi_lift(bank, ratio))
    assert bank.rollover.phi_lift < 0.9 * _phi_lift(bank, 1.0)  # the CG raised
    # kept as assumed, across a restart and in the state file
    bank.reset()
    ratio = roll_parameters(bank.e5.coefficients)[0] / sheet_gain
    assert bank.unloaded.assumed and bank.rollover.phi_lift == pytest.approx(_phi_lift(bank, ratio))
    state = bank.adaptation_state()
    assert state["unloaded_gain"] == sheet_gain and state["unloaded_assumed"] is True
    # then a drive of the car unloaded (its gain within the tolerance): that is the car
    unloaded = RollCoefficients(d_r1=1.3 * sheet_gain * TRUE.c_r2, c_r1=TRUE.c_r1, c_r2=TRUE.c_r2)
    ay_m, p_m, _, phi = drive_with_roll(120.0, seed=1, true=unloaded)
    after = EstimatorBank(sheet, CONFIG)
    after.restore_adaptation(state)
    assert after.unloaded.assumed
    for a, p, f in zip(ay_m, p_m, phi, strict=True):
        after.step(turning(a, p, f), DT)
    assert not after.unloaded.assumed
    assert after.unloaded.gain == pytest.approx(1.3 * sheet_gain, rel=0.03)
    assert after.rollover.phi_lift == pytest.approx(_phi_lift(after, 1.0))


def test_the_accelerometer_bias_is_learnt_where_turns_only_pass_through_zero():
    """A 0.2 Hz weave at 20 m/s with no real straight, a_y,m biased by 0.05 m/s^2 and the
    yaw gyro by 0.3 deg/s: the samples that pass the straight test are the zero
    crossings, chosen by their own a_y,m; less v_x r, their mean is still the bias."""
    vehicle = VehicleParams()
    bank = EstimatorBank(vehicle, CONFIG)
    rng = np.random.default_rng(0)
    vx = 20.0
    for k in range(round(120.0 / DT)):
        a = 1.5 * math.sin(2 * math.pi * 0.2 * k * DT)
        r = a / vx
        half = r * vehicle.track / 2.0
        bank.step(
            Inputs(
                wheel_fl=vx - half,
                wheel_fr=vx + half,
                wheel_rl=vx - half,
                wheel_rr=vx + half,
                ay_m=a + 0.05 + rng.normal(0.0, 0.02),
                yaw_rate=r + math.radians(0.3),
                delta_f=a * (vehicle.a + vehicle.b) / vx**2,
                roll_rate=0.0,
                valid=ALL_INPUTS,
            ),
            DT,
        )
    state = bank.adaptation_state()
    assert bank.straight_bias.seconds > 10.0  # the zero crossings did count
    assert state["accel_bias"] == pytest.approx(0.05, abs=0.005)
