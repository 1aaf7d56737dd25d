"""The estimator bank: every estimator of the paper, stepped side by side, one call a step.

    bank = EstimatorBank(vehicle, config)
    states = bank.step(inputs, dt)

Each step runs E1..E6, the speed filter and both lateral-velocity integrations, then picks
one primary value per state from what the valid inputs allow. With `primary = "rollcan"`
(the default):
- roll and roll rate: E5 when the accelerometer is usable (with the roll-rate sensor if
  there is one), else E1 (roll rate, above the minimum speed), else E3;
- lateral velocity: E6 when accelerometer, yaw rate and wheel speeds are usable, else E1,
  else E3.
With `primary = "paper"`, as the paper concludes: roll from E2 with the roll-rate sensor,
else E4; v_y from the new method (8)-(10). Invalid or non-finite inputs are never used; a
primary with no usable source holds its last value and is flagged invalid, and a v_y held
back by the sideslip bound is flagged invalid too. No input makes the bank raise or
output NaN.

A step longer than `max_dt` (a stalled loop, of any length) restarts every estimator as
at start-up and is run with the last normal step size; the output says so (`restarted`).
"""

from __future__ import annotations

import math

from rollcan.estimation.adaptation import (
    BANDS,
    RollAdaptation,
    RollChoice,
    StraightBias,
    UnloadedGain,
    choose,
    configured_rel_std,
    roll_parameters,
)
from rollcan.estimation.config import EstimatorConfig
from rollcan.estimation.frozen import FrozenInputs
from rollcan.estimation.lateral_rise import LateralAccelRise
from rollcan.estimation.lateral_velocity import (
    AnchoredIntegrator,
    HeldFlag,
    KinematicCheck,
    LeakyIntegrator,
    SideslipBound,
    no_slip_vy,
    vy_rate_new,
    vy_rate_old,
)
from rollcan.estimation.road_tilt import RoadBank, RoadGrade, RoadRollRate, YawGyroBias
from rollcan.estimation.roll_1dof import OpenLoopRoll, RollRateKF
from rollcan.estimation.roll_bias_kf import RollBiasKF
from rollcan.estimation.rollover import RolloverMonitor, loaded_vehicle
from rollcan.estimation.sample_age import carried_rate
from rollcan.estimation.signals import ALL_INPUTS, Estimator, Input, Inputs, States, input_set
from rollcan.estimation.speed import SpeedFilter, wheel_speed_vx
from rollcan.estimation.yaw_roll_kf import YawRollDiscretisations, YawRollKF
from rollcan.vehicle import G, VehicleParams

_FOLLOWS_GYRO = (Estimator.E5, Estimator.E2)
"""The roll sources whose roll rate follows the roll gyro's samples (and their age)."""
_USED_BY_BANK = int(ALL_INPUTS & ~Input.LONG_ACCEL)  # a_x,m: only the road's grade uses it
# Plain-int bits for the hot path: IntFlag operators are slow.
_AY, _R, _P, _STEER, _AX = (
    int(f)
    for f in (Input.LAT_ACCEL, Input.YAW_RATE, Input.ROLL_RATE, Input.STEER, Input.LONG_ACCEL)
)
_WHEELS = int(Input.WHEEL_FL | Input.WHEEL_FR | Input.WHEEL_RL | Input.WHEEL_RR)

GYRO_BIAS_LIMIT = math.radians(3.0)
"""rad/s: the largest roll-gyro bias a restored state may hold. MEMS gyros' zero-rate
offsets are within +-1 to 3 deg/s over temperature (the reference car's is 0.2 deg/s,
E5's prior sigma 0.5 deg/s); far below the 5 rad/s an input may read (PLAUSIBLE_LIMIT),
which would pass a bias that turns a 5 deg roll into a warning."""
ACCEL_BIAS_LIMIT = 1.0
"""m/s^2: the largest lateral-accelerometer bias a restored state may hold: offsets are
tenths of a m/s^2 (the reference car's 0.05, E5's prior sigma 0.2); 1 m/s^2 is the
sensor mounted 6 deg askew. A state beyond either is a damaged or foreign file."""
_PRIOR_SIGMAS = 5.0
"""A configured prior wider than the defaults widens the limits: never below this many
of its sigmas."""


def bias_limits(config: EstimatorConfig) -> tuple[float, float]:
    """(gyro rad/s, accelerometer m/s^2): the largest biases `restore_adaptation` takes."""
    return (
        max(GYRO_BIAS_LIMIT, _PRIOR_SIGMAS * config.initial_sigma_gyro_bias),
        max(ACCEL_BIAS_LIMIT, _PRIOR_SIGMAS * config.initial_sigma_accel_bias),
    )


class EstimatorBank:
    """Runs E1, E2, E3, E4 and both v_y methods; `step` returns all of them as States."""

    def __init__(self, vehicle: VehicleParams, config: EstimatorConfig | None = None) -> None:
        self.vehicle = vehicle
        self.config = config or EstimatorConfig()
        self._start()

    def _start(self) -> None:
        """Every estimator and all step state as at start-up."""
        vehicle, c = self.vehicle, self.config
        roll = vehicle.roll_coefficients()
        yaw_roll = YawRollDiscretisations(vehicle, c)  # E1 and E3: one model, one cache
        self.e1 = YawRollKF(vehicle, c, uses_roll_rate=True, model=yaw_roll)
        self.e2 = RollRateKF(roll, c)
        self.e3 = YawRollKF(vehicle, c, uses_roll_rate=False, model=yaw_roll)
        self.e4 = OpenLoopRoll(roll)
        self.speed = SpeedFilter(c.speed_filter_hz, c.speed_filter_zeta, c.speed_filter_dv1)
        self.vy_old = LeakyIntegrator(c.tau_vy_old)
        self.vy_new = LeakyIntegrator(c.tau_vy_new)
        self.e5 = RollBiasKF(roll, c)
        self.e6 = AnchoredIntegrator(c)
        self.sideslip = SideslipBound(
            c.vy_beta_min, c.vy_beta_max, c.e6_linear_limit, c.vy_beta_hold
        )
        self._vy_old_flag, self._vy_new_flag = HeldFlag(c.vy_flag_hold), HeldFlag(c.vy_flag_hold)
        self._rollcan_primary = c.primary == "rollcan"
        self.rollover = RolloverMonitor(vehicle, c)
        self.ay_rise = LateralAccelRise(c.lookahead)
        # Online adaptation of the roll model: learns from a_y,m and p_m; its model is used
        # where it beats the vehicle file's (rollcan.estimation.adaptation.choose).
        self.adaptation = RollAdaptation(roll, c) if c.adapt else None
        self._configured_rel = configured_rel_std(vehicle.roll is not None, c)
        self.straight_bias = StraightBias()
        self.kinematics = KinematicCheck(c.e6_linear_limit)
        self.frozen_inputs = FrozenInputs()
        self.yaw_bias = YawGyroBias(vehicle.track, limit=GYRO_BIAS_LIMIT)
        self.road_bank = RoadBank(linear_limit=c.e6_linear_limit)
        self.road_rate = RoadRollRate()
        self.road_grade = RoadGrade()
        self._road_tilt = c.road_tilt
        self.roll_choice = RollChoice(roll, (False, False, False))
        # a calibration is made on the car unloaded; a data sheet's gain may be off
        calibrated = vehicle.roll is not None
        self.unloaded = UnloadedGain(roll.roll_gain if calibrated else None, roll.roll_gain)
        self._since_choice = 0.0
        self._last = States()
        self._vx_wheels = 0.0  # last usable un-driven wheel speed, m/s (old method, eq. 7)
        self._dt = c.max_dt  # s, the last step size up to max_dt (restarts run at it)

    def reset(self) -> None:
        """Forget all state, as at start-up, but what the adaptation has learnt."""
        learnt, unloaded = self.adaptation_state(), self.unloaded
        self._start()
        self.unloaded = unloaded  # with its run of steady estimates (the state has no room)
        self._restore(learnt)  # its own state: not checked (and never refused mid-drive)

    @property
    def last(self) -> States:
        """The States of the last step (all zero before the first)."""
        return self._last

    # --- online adaptation -----------------------------------------------------------------

    def adaptation_state(self) -> dict[str, object]:
        """What the bank has learnt of the car (plain numbers): the adaptation's sums, E5's
        roll-gyro bias and the accelerometer's bias from straight driving, each with its
        variance. `restore_adaptation` takes it back.

        E5's own accelerometer-bias state is not kept: with a roll-rate gyro it also takes
        up the roll model's gain error in every turn, so only what straight driving shows
        (a_y,m with no side force) is the sensor's.
        """
        x, P = self.e5.kf.x, self.e5.kf.P
        state: dict[str, object] = {
            "gyro_bias": x[2],
            "gyro_bias_var": P[7],
            "accel_bias": self.straight_bias.mean,
            "accel_bias_var": self.straight_bias.variance(self.config),
        }
        if self.adaptation is not None:
            state["roll"] = self.adaptation.state()
        if self.unloaded.gain is not None:
            state["unloaded_gain"] = self.unloaded.gain
            if self.unloaded.assumed:
                state["unloaded_assumed"] = True
        return state

    def restore_adaptation(self, state: dict[str, object], new_drive: bool = True) -> None:
        """Start from what an earlier run learnt: ValueError, in one line, if `state` is not
        that or its biases are beyond `bias_limits` (nothing of it is taken then). From a
        `new_drive` (a standstill since), the roll regression's evidence counts
        `adapt_carry_over` of its weight: the estimate is the same, but a load put on since
        moves it within the drive."""
        numbers = ("gyro_bias", "gyro_bias_var", "accel_bias", "accel_bias_var")
        values = [state.get(k) for k in numbers]
        if not all(isinstance(v, int | float) and not isinstance(v, bool) for v in values):
            raise ValueError(f"adaptation state: {', '.join(numbers)} must be numbers")
        gyro, gyro_var, accel, accel_var = (float(v) for v in values)  # type: ignore[arg-type]
        if not (math.isfinite(gyro) and math.isfinite(accel) and gyro_var >= 0 and accel_var > 0):
            raise ValueError("adaptation state: finite biases, variances >= 0 (inf: unknown)")
        gyro_limit, accel_limit = bias_limits(self.config)
        for name, value, limit, unit, scale in (
            ("gyro_bias", gyro, gyro_limit, "deg/s", math.degrees(1.0)),
            ("accel_bias", accel, accel_limit, "m/s^2", 1.0),
        ):
            if abs(value) > limit:
                raise ValueError(
                    f"adaptation state: {name} = {value:g} ({value * scale:.3g} {unit}) is not "
                    f"a sensor's bias: more than {limit * scale:.3g} {unit}"
                )
        unloaded = state.get("unloaded_gain")
        if unloaded is not None:
            lo, hi = BANDS["K"]
            gain = self.vehicle.roll_coefficients().roll_gain
            if not (
                isinstance(unloaded, int | float)
                and not isinstance(unloaded, bool)
                and lo * gain <= unloaded <= hi * gain
            ):
                raise ValueError(
                    f"adaptation state: unloaded_gain = {unloaded!r} is not this car's roll "
                    f"gain: outside {lo:g}-{hi:g} x the vehicle file's {gain:.4g} rad/(m/s^2)"
                )
        if not isinstance(state.get("unloaded_assumed", False), bool):
            raise ValueError("adaptation state: unloaded_assumed must be true or false")
        self._restore(state, self.config.adapt_carry_over if new_drive else 1.0)

    def _restore(self, state: dict[str, object], weight: float = 1.0) -> None:
        gyro, gyro_var, accel, accel_var = (
            float(state[k])  # type: ignore[arg-type]
            for k in ("gyro_bias", "gyro_bias_var", "accel_bias", "accel_bias_var")
        )
        if self.adaptation is not None and isinstance(state.get("roll"), dict):
            self.adaptation.restore(state["roll"], weight)  # type: ignore[arg-type]
        unloaded = state.get("unloaded_gain")
        if isinstance(unloaded, int | float):
            self.unloaded.gain = float(unloaded)
            self.unloaded.assumed = state.get("unloaded_assumed") is True
        if math.isfinite(accel_var):
            self.straight_bias.restore(accel, accel_var, self.config)
        self.e5.restore_biases(gyro, gyro_var, accel, accel_var)
        self._choose_roll_model()

    def _choose_roll_model(self) -> None:
        """Use the adapted roll model where it is known better (or the file's is refuted)."""
        if self.adaptation is None:
            return
        configured = self.vehicle.roll_coefficients()
        estimate = self.adaptation.estimate()
        choice = choose(configured, self._configured_rel, estimate)
        old = roll_parameters(self.roll_choice.coefficients)
        new = roll_parameters(choice.coefficients)
        changed = any(abs(n / o - 1.0) > 0.005 for n, o in zip(new, old, strict=True))
        self.roll_choice = choice
        unloaded = self.unloaded.gain
        self.unloaded.observe(estimate if choice.adapted[0] else None)
        if not changed and self.unloaded.gain == unloaded:
            return
        roll = choice.coefficients
        self.e2 = self.e2.with_coefficients(roll)
        self.e4 = self.e4.with_coefficients(roll)
        self.e5 = self.e5.with_coefficients(roll)
        self.rollover = self.rollover.with_vehicle(
            loaded_vehicle(self.vehicle, roll, self.unloaded.load_ratio(new[0]))
        )

    def step(self, inputs: Inputs, dt: float) -> States:
        """Advance every estimator by `dt` seconds with this snapshot of the inputs.

        dt longer than `config.max_dt` restarts the bank first (States.restarted).
        """
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a finite number of seconds > 0, got {dt!r}")
        if dt > self.config.max_dt:
            previous = self._dt
            self.reset()
            states = self.step(inputs, previous)
            states.restarted = True
            return states
        self._dt = dt
        usable = inputs.usable_bits() & _USED_BY_BANK
        last = self._last
        # Python floats from here on: the filters run on plain floats (numpy scalars work
        # but are slower, and the outputs are floats either way).
        delta = float(inputs.delta_f) if usable & _STEER else None
        frozen = self.frozen_inputs.step(inputs, usable, delta, last.vx, dt)
        usable &= ~frozen
        ay = float(inputs.ay_m) if usable & _AY else None
        r_raw = float(inputs.yaw_rate) if usable & _R else None
        wheels = (
            (inputs.wheel_fl, inputs.wheel_fr, inputs.wheel_rl, inputs.wheel_rr)
            if usable & _WHEELS == _WHEELS
            else None
        )
        # the road: a roll gyro reads the road's roll rate too, the yaw gyro its bias
        tilt = self._road_tilt
        bank = self.road_bank.bank
        r_bias = self.yaw_bias.step(r_raw, wheels, last.vx, ay, dt) if tilt else 0.0
        r_m = r_raw - r_bias if r_raw is not None else None
        p_gyro = float(inputs.roll_rate) if usable & _P else None
        p_m = p_gyro
        if tilt and p_gyro is not None:
            # the last step's model rate and settled flag: both are updated further down
            road_rate = self.road_rate.step(p_gyro, self.e4.x[1], self.road_bank.settled, dt)
            p_m = p_gyro - road_rate
        out = States(used=input_set(usable), frozen=input_set(frozen))

        # Longitudinal speed, eq. (8)-(9); held when no wheel speed is usable.
        vx_m, vx_wheels = wheel_speed_vx(inputs, usable, self.vehicle.driven_axle)
        if vx_m is not None and vx_wheels is not None:  # both or neither
            out.vx = self.speed.step(vx_m, dt)
            out.vx_valid = True
            self._vx_wheels = vx_wheels
        else:
            out.vx = last.vx

        # 1-DOF roll: E2 (roll-rate KF) and E4 (open loop); without a_y,m they coast.
        self.e2.step(ay if ay is not None else 0.0, dt, p_m)
        self.e4.step(ay if ay is not None else 0.0, dt)
        straight = self._straight(delta, r_m, ay, out)
        self.e5.step(ay if ay is not None else 0.0, dt, p_m, straight)
        if straight and ay is not None and r_m is not None:  # (straight needs both)
            # less the side force where the yaw gyro's bias is known: the samples that
            # pass the straight test are chosen by their own a_y,m, and where a turn's a_y
            # only passes through zero they are those nearest zero, not the bias
            if tilt and self.yaw_bias.seconds >= self.yaw_bias.min_evidence:
                self.straight_bias.add(ay - r_m * out.vx - G * math.sin(self.e5.kf.x[0]), dt)
            else:
                self.straight_bias.add(ay, dt)
        self._guard_1dof()
        if self.adaptation is not None:
            # the last step's v_x and roll: a biased or stuck yaw gyro upsets the kinematics;
            # judged on the gyro as it reads (the bias estimate would take up a fault)
            consistent = self.kinematics.step(ay, r_raw, last.vx, last.phi, dt)
            # the gyro as it reads: the road's rate is what the gyro shows beyond the roll
            # model, and would carry the model's own error into what it learns
            self.adaptation.step(ay, p_gyro, dt, kinematics_ok=consistent)
            self._since_choice += dt
            if self._since_choice >= self.config.adapt_apply_interval:
                self._since_choice = 0.0
                self._choose_roll_model()
            # a frozen sensor is a fault too, though the adaptation sees it only as missing
            out.adaptation_fault = self.adaptation.fault is not None or bool(frozen)
        out.roll_adapted = self.roll_choice.any_adapted
        # The filters' states are tuples of Python floats (the inputs are converted above).
        out.e2_phi, out.e2_p = self.e2.kf.x
        out.e4_phi, out.e4_p = self.e4.x
        out.e5_phi, out.e5_p, out.e5_gyro_bias, out.e5_accel_bias = self.e5.kf.x

        # 3-DOF yaw-roll: E1 and E3 above the minimum speed, held below it.
        out.low_speed = not (out.vx_valid and out.vx >= self.config.min_speed)
        three_dof = not out.low_speed and delta is not None
        # below it the tyres barely slip: v_y is what the kinematics allow
        vy_kinematic = (
            no_slip_vy(r_m, delta, out.vx, self.vehicle.a, self.vehicle.b)
            if out.low_speed and out.vx_valid
            else None
        )
        if three_dof and delta is not None:  # (three_dof says so: again for the type checker)
            sin_bank = math.sin(bank)
            self.e1.step(out.vx, delta, dt, r_m, p_m, sin_bank)
            vy_before = self.e3.kf.x[0]
            self.e3.step(out.vx, delta, dt, r_m, None, sin_bank)
            vy_rate = (self.e3.kf.x[0] - vy_before) / dt
            self._guard_3dof(r_m, out)
        else:
            vy_rate = 0.0
            held_r = r_m if r_m is not None else 0.0
            held_phi, held_p = (out.e2_phi, out.e2_p) if p_m is not None else (out.e4_phi, 0.0)
            held_vy = vy_kinematic if vy_kinematic is not None else 0.0
            self.e1.hold(held_r, held_phi, held_p, held_vy)
            self.e3.hold(held_r, out.e4_phi, 0.0, held_vy)
        out.e1_vy, out.e1_r, out.e1_phi, out.e1_p = self.e1.kf.x
        out.e3_vy, out.e3_r, out.e3_phi, out.e3_p = self.e3.kf.x

        self._choose_roll(out, ay is not None, p_m is not None, three_dof, last)
        if p_m is not None and ay is not None and out.phi_source in _FOLLOWS_GYRO:
            # the rate follows the gyro's sample: carried to this step's time by its age
            a = ay - out.e5_accel_bias if out.phi_source is Estimator.E5 else ay
            roll_accel = self.roll_choice.coefficients.roll_accel(a, out.phi, out.p)
            out.p = carried_rate(out.p, roll_accel, inputs.roll_rate_age)
        ay_unbiased = ay - out.e5_accel_bias if ay is not None else None
        if tilt:
            self._road(out, ay_unbiased, r_m, vy_rate, delta, vx_m, inputs, usable, dt)
        else:
            out.phi_abs = out.phi
        if vy_kinematic is None:
            self._lateral_velocity(out, ay, r_m, delta, self._vx_wheels, dt, three_dof)
            self._choose_vy(out, ay is not None and r_m is not None, three_dof, last)
        else:
            self._kinematic_vy(out, vy_kinematic, ay, dt)

        # Rollover index from the primary roll and the measured (or modelled) a_y,m.
        if ay is not None:
            ay_index = ay
        elif r_m is not None and out.vx_valid:
            ay_index = r_m * out.vx + G * math.sin(out.phi)
        else:
            ay_index = G * math.sin(out.phi)
        if ay is not None and out.phi_source is Estimator.E5:
            ay_index -= out.e5_accel_bias
        rise = self.ay_rise.step(ay_index if ay is not None else None, delta, dt)
        risk = self.rollover.assess(ay_index, out.phi, out.p, dt, rise)
        out.ltr, out.time_to_rollover = risk.ltr, risk.time_to_rollover
        out.rollover_index, out.warning_level = risk.index, risk.level
        out.wheel_lift = risk.wheel_lift
        self._last = out
        return out

    def _road(
        self,
        out: States,
        ay: float | None,
        r_m: float | None,
        vy_rate: float,
        delta: float | None,
        vx_m: float | None,
        inputs: Inputs,
        usable: int,
        dt: float,
    ) -> None:
        """The road's bank and grade (road_tilt), from a_y,m less its bias (m/s^2), r_m
        less its bias (rad/s), E3's dv_y/dt (m/s^2) and the wheels' v_x (m/s)."""
        phi = out.phi if out.phi_valid else 0.0
        road_rate = self.road_rate.rate if int(out.used) & _P else None
        out.bank = self.road_bank.step(ay, r_m, out.vx, vy_rate, phi, delta, dt, road_rate)
        out.bank_valid = self.road_bank.valid
        out.bank_confounded = self.road_bank.confounded
        out.phi_abs = out.phi + out.bank
        # a_x,m is not in `usable` (only the grade uses it; the fault bits stay as they were)
        ax = float(inputs.ax_m) if inputs.usable_bits() & _AX else None
        out.grade = self.road_grade.step(ax, vx_m, dt, self.road_bank.steady)
        out.grade_valid = self.road_grade.valid

    def _straight(
        self, delta: float | None, r_m: float | None, ay: float | None, out: States
    ) -> bool:
        """Driving straight on the evidence of steering, yaw rate, a_y,m and speed."""
        c = self.config
        return (
            delta is not None
            and r_m is not None
            and ay is not None
            and out.vx_valid
            and abs(delta) < c.straight_max_steer
            and abs(r_m) < c.straight_max_yaw_rate
            and abs(ay) < c.straight_max_ay
            and out.vx > c.straight_min_speed
        )

    def _choose_roll(
        self, out: States, has_ay: bool, has_p: bool, three_dof: bool, last: States
    ) -> None:
        if has_ay and self._rollcan_primary:
            out.phi, out.p, out.phi_source = out.e5_phi, out.e5_p, Estimator.E5
        elif has_ay and has_p:
            out.phi, out.p, out.phi_source = out.e2_phi, out.e2_p, Estimator.E2
        elif has_ay:
            out.phi, out.p, out.phi_source = out.e4_phi, out.e4_p, Estimator.E4
        elif three_dof and has_p:
            out.phi, out.p, out.phi_source = out.e1_phi, out.e1_p, Estimator.E1
        elif three_dof:
            out.phi, out.p, out.phi_source = out.e3_phi, out.e3_p, Estimator.E3
        else:
            out.phi, out.p, out.phi_source = last.phi, last.p, Estimator.NONE
        out.phi_valid = out.p_valid = out.phi_source is not Estimator.NONE

    def _lateral_velocity(
        self,
        out: States,
        ay: float | None,
        r_m: float | None,
        delta: float | None,
        vx_wheels: float,
        dt: float,
        three_dof: bool,
    ) -> None:
        if ay is not None and r_m is not None:
            rate_old = vy_rate_old(ay, r_m, vx_wheels)
            rate_new = vy_rate_new(ay, r_m, out.vx, out.phi_abs if out.phi_valid else out.bank)
        else:
            rate_old = rate_new = 0.0  # no kinematics: let the leak pull towards zero
        bound = self.sideslip.step(ay, out.vx, dt)
        for integrator, flag, rate in (
            (self.vy_old, self._vy_old_flag, rate_old),
            (self.vy_new, self._vy_new_flag, rate_new),
        ):
            integrator.step(rate, dt)
            flag.step(dt)
            if integrator.clip(bound):
                flag.raise_()
        out.vy_old, out.vy_new = self.vy_old.y, self.vy_new.y
        # E3, not E1: E1 takes the roll gyro's bias into its states, and v_y with them.
        anchor = out.e3_vy if three_dof and r_m is not None else None
        sin_bank = math.sin(out.bank)
        # straight: no side force but what holds the car on the cross slope
        straight = (
            delta is not None
            and ay is not None
            and out.vx_valid
            and abs(delta) < self.config.straight_max_steer
            and abs(ay - G * sin_bank) < self.config.straight_max_ay
            and out.vx > self.config.straight_min_speed
        )
        vy_straight = (
            self.e3.model.steady_vy(out.vx, delta, sin_bank)
            if self._road_tilt
            and straight
            and delta is not None
            and out.vx >= self.config.min_speed
            else 0.0
        )
        out.e6_vy = self.e6.step(rate_new, ay, anchor, dt, straight, bound, vy_straight)

    def _kinematic_vy(self, out: States, vy: float, ay: float | None, dt: float) -> None:
        """Every v_y estimate follows the no-slip `vy` (m/s), the primary flagged as such;
        the integrations start from it when the speed rises again."""
        self.sideslip.step(ay, out.vx, dt)
        for integrator, flag in (
            (self.vy_old, self._vy_old_flag),
            (self.vy_new, self._vy_new_flag),
        ):
            integrator.reset(vy)
            flag.step(dt)
        out.vy_old = out.vy_new = vy
        out.e6_vy = self.e6.follow(vy, dt)
        out.vy, out.vy_source, out.vy_valid = vy, Estimator.KINEMATIC, True

    def _choose_vy(self, out: States, has_kinematics: bool, three_dof: bool, last: States) -> None:
        if has_kinematics and out.vx_valid and self._rollcan_primary:
            out.vy, out.vy_source = out.e6_vy, Estimator.E6
        elif has_kinematics and out.vx_valid:
            out.vy, out.vy_source = out.vy_new, Estimator.VY_NEW
        elif three_dof and int(out.used) & (_R | _P):
            out.vy, out.vy_source = out.e1_vy, Estimator.E1
        elif three_dof:
            out.vy, out.vy_source = out.e3_vy, Estimator.E3
        else:
            out.vy, out.vy_source = last.vy, Estimator.NONE
        if out.vy_source is Estimator.E6:
            out.vy_valid = not self.e6.flag.up
        elif out.vy_source is Estimator.VY_NEW:
            out.vy_valid = not self._vy_new_flag.up
        else:
            out.vy_valid = out.vy_source is not Estimator.NONE

    def _guard_1dof(self) -> None:
        # Finite inputs keep these finite; a restart protects against anything else.
        if not all(map(math.isfinite, self.e2.kf.x)):
            self.e2.reset()
        if not all(map(math.isfinite, self.e4.x)):
            self.e4.reset()
        if not all(map(math.isfinite, self.e5.kf.x)):
            self.e5.reset()

    def _guard_3dof(self, r_m: float | None, out: States) -> None:
        for kf in (self.e1, self.e3):
            if not all(map(math.isfinite, kf.kf.x)):
                kf.hold(r_m if r_m is not None else 0.0, out.e4_phi, 0.0)
