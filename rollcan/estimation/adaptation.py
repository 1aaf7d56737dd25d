"""Online estimation of the 1-DOF roll model while the car drives (docs/adaptation.md).

    adaptation = RollAdaptation(start, config)
    adaptation.step(ay_m, p_m, dt, healthy)        # every loop step
    estimate = adaptation.estimate()               # K, w_n, zeta with relative std errors

Eq. (5) differentiated once, in the roll rate the gyro measures:

    p'' + c_r1 p' + c_r2 p = d_r1 a_y,m'

is linear in theta = (c_r1, c_r2, d_r1). Both signals pass the same band-pass state-variable
filter, s-free below `ADAPT_HIGH_PASS` (which removes the gyro's and accelerometer's biases
and any road bank) and a third-order low-pass at `adapt_bandwidth` that gives the filtered
signal's first and second derivatives without differencing noise. The regression
p_f'' = -c_r1 p_f' - c_r2 p_f + d_r1 a_f' is then solved by least squares with exponential
forgetting (time constant `adapt_memory`). Its regressors carry the sensors' noise, which
biases ordinary least squares towards a slow, light roll (a 20 % low w_n on the reference
cars); the noise's own contribution, known from the sensors' noise figures and the
filter (a discrete Lyapunov equation), is subtracted: bias-compensated least squares
(Stoica and Soederstroem). The sums are only updated while the data determine the
parameters: in the linear range, with both sensors healthy, quiet and not stuck, the
kinematics consistent, and a_y,m moving (otherwise the forgetting would erase what was
learnt while nothing new comes in).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from scipy.linalg import solve_discrete_lyapunov

from rollcan.estimation.config import EstimatorConfig
from rollcan.estimation.discretize import zoh
from rollcan.estimation.kalman import StepSizeCache, flat
from rollcan.vehicle import G, RollCoefficients

ADAPT_HIGH_PASS = 0.05
"""Hz: the state-variable filter's high-pass corner (biases and road bank below it)."""
SETTLE = 3.0
"""s: after a restart of the filters (a fault, the non-linear range), their memory of the
excluded data has decayed below 1 % at the default bandwidth."""
STUCK_SAMPLES = 30
"""Consecutive identical roll-rate samples (while a_y,m moves) that mean a stuck sensor."""
NOISE_MEMORY = 2.0
"""s: time constant of the sensors' noise estimates."""
NOISE_LIMIT = 3.0
"""A sensor whose noise estimate exceeds its configured figure this many times freezes the
adaptation (bias-compensation needs the noise figure to be right)."""
EXCITATION = 3.0
"""Learning needs the filtered a_y,m' to exceed its noise this many times, RMS over the
last `EXCITATION_MEMORY` s. (Not sample by sample: choosing samples by their own noisy
regressor would break the noise compensation.)"""
EXCITATION_MEMORY = 2.0
"""s: time constant of the excitation's RMS."""
MIN_LEARNT = 20.0
"""s of learning before any estimate is given: a few seconds of one steering pattern can
look certain and be wrong (the correlation factor is an approximation)."""
LINEAR_LIMIT = 0.5 * 9.81
"""m/s^2: |a_y,m| above this is beyond the linear range (rollcan calibrate's limit)."""
BANDS = {"K": (0.6, 2.5), "w_n": (0.45, 1.6), "zeta": (0.3, 3.0)}
"""Plausible range of each adapted parameter, as a factor of its configured value: a roof
load can nearly double a van's roll gain and nearly triple its roll inertia (400 kg 0.5 m
above the Vanagon's roof: K x1.9, w_n x0.57); nothing halves the gain."""


STUCK_GYRO = "roll-rate sensor stuck"
NOISY_ACCELEROMETER = "accelerometer noisier than its figure"
NOISY_GYRO = "roll-rate sensor noisier than its figure"
KINEMATICS = "lateral kinematics inconsistent (yaw gyro)"
FAULTS = frozenset((STUCK_GYRO, NOISY_ACCELEROMETER, NOISY_GYRO, KINEMATICS))
"""Reasons to freeze that are a sensor's fault (flagged in the output), not a pause."""


@dataclass(frozen=True, slots=True)
class RollEstimate:
    """The adapted roll model: gain K (rad per m/s^2), natural frequency w_n (rad/s),
    damping ratio zeta, each with its relative standard error (inf: undetermined)."""

    gain: float
    w_n: float
    zeta: float
    rel_std: tuple[float, float, float]
    """(K, w_n, zeta)."""

    @property
    def coefficients(self) -> RollCoefficients:
        return RollCoefficients(
            d_r1=self.gain * self.w_n**2, c_r1=2.0 * self.zeta * self.w_n, c_r2=self.w_n**2
        )


def roll_parameters(c: RollCoefficients) -> tuple[float, float, float]:
    """(K, w_n, zeta) of eq. (6)'s coefficients."""
    w_n = math.sqrt(c.c_r2)
    return c.d_r1 / c.c_r2, w_n, c.c_r1 / (2.0 * w_n)


class _BandFilter:
    """The state-variable filter, (z, x, x', x''): z the high-pass's low state,
    x''' = w^3 (u - z - x) - 3 w^2 x' ... (three poles at -w), driven by u."""

    def __init__(self, bandwidth_hz: float) -> None:
        wf, wh = 2.0 * math.pi * bandwidth_hz, 2.0 * math.pi * ADAPT_HIGH_PASS
        A = np.zeros((4, 4))
        B = np.zeros((4, 1))
        A[0, 0], B[0, 0] = -wh, wh  # z' = wh (u - z): u - z is the high-passed input
        A[1, 2] = A[2, 3] = 1.0
        A[3] = [-(wf**3), -(wf**3), -3.0 * wf**2, -3.0 * wf]
        B[3, 0] = wf**3
        self.A, self.B = A, B
        self._cache = StepSizeCache(self._make)

    def _make(self, dt: float) -> tuple[tuple[float, ...], tuple[float, ...], np.ndarray]:
        Ad, Bd = zoh(self.A, self.B, dt)
        return flat(Ad), flat(Bd), Ad

    def matrices(self, dt: float) -> tuple[tuple[float, ...], tuple[float, ...], np.ndarray]:
        """(Ad row-major, Bd, Ad as an array) for a step of `dt` s."""
        return self._cache.get(dt)

    def noise(self, dt: float, sigma: float) -> np.ndarray:
        """Covariance of (x, x', x'') for white noise of `sigma` on the input, per sample."""
        Ad, Bd = zoh(self.A, self.B, dt)
        W: np.ndarray = solve_discrete_lyapunov(Ad, np.outer(Bd[:, 0], Bd[:, 0]) * sigma**2)
        return W[1:, 1:]


def _advance(
    x: tuple[float, ...], a: tuple[float, ...], b: tuple[float, ...], u: float
) -> tuple[float, float, float, float]:
    x0, x1, x2, x3 = x
    return (
        a[0] * x0 + a[1] * x1 + a[2] * x2 + a[3] * x3 + b[0] * u,
        a[4] * x0 + a[5] * x1 + a[6] * x2 + a[7] * x3 + b[1] * u,
        a[8] * x0 + a[9] * x1 + a[10] * x2 + a[11] * x3 + b[2] * u,
        a[12] * x0 + a[13] * x1 + a[14] * x2 + a[15] * x3 + b[3] * u,
    )


class RollAdaptation:
    """Bias-compensated least squares with forgetting on the band-limited eq. (6).

    `frozen` names why the last step did not learn (None while it learns); `estimate()`
    gives the model with its standard errors, None until the data determine it at all.
    """

    def __init__(self, start: RollCoefficients, config: EstimatorConfig) -> None:
        self.config = config
        self.start = start
        self._filter = _BandFilter(config.adapt_bandwidth)
        self._noise_dt = -1.0
        self._per_step = StepSizeCache(self._make_per_step)
        self._restart_filters()
        self.clear()

    # --- the learnt sums -----------------------------------------------------------------

    def clear(self) -> None:
        """Forget everything learnt."""
        # R: sum of phi phi' (packed 3x3), r: sum of phi y, yy: sum of y^2, weight: sum of 1
        self.sums = [0.0] * 10 + [0.0]
        self._carried = False  # restored from a run that had learnt long enough
        # (carried sums, their weight) while they may still be dropped, and their decay since
        self._carry: tuple[list[float], float] | None = None
        self._carry_decay = 1.0
        self.dt = 0.01
        """s, the step the sums were taken at (their noise terms depend on it)."""
        self.frozen: str | None = "starting"
        self._ay_noise = self._p_noise = 0.0
        self._stuck = 0

    @property
    def fault(self) -> str | None:
        """The sensor fault that froze the last step, if that is why it did not learn."""
        return self.frozen if self.frozen in FAULTS else None

    @property
    def weight(self) -> float:
        """Samples in the sums (forgetting-weighted)."""
        return self.sums[10]

    def _restart_filters(self) -> None:
        self._xp = self._xa = (0.0, 0.0, 0.0, 0.0)
        self._since_restart = 0.0
        self._excitation = 0.0  # mean square of a_f', (m/s^3)^2
        self._previous: tuple[float, float] | None = None  # last (a_y,m, p_m)
        self._before: tuple[float, float] | None = None  # the one before it

    # --- one step ------------------------------------------------------------------------

    def step(
        self, ay_m: float | None, p_m: float | None, dt: float, kinematics_ok: bool = True
    ) -> None:
        """Feed one step of a_y,m (m/s^2) and p_m (rad/s), None where not usable.

        `kinematics_ok` is False while the lateral kinematics disagree (a biased or stuck
        yaw gyro, `lateral_velocity.KinematicCheck`); nothing is learnt then.
        """
        if ay_m is None or p_m is None:
            self._restart_filters()
            self.frozen = "no roll-rate sensor" if p_m is None else "no lateral acceleration"
            return
        if abs(ay_m) > LINEAR_LIMIT:
            self._restart_filters()
            self.frozen = "beyond the linear range"
            return
        a, b, fade, lam, threshold = self._per_step.get(dt)
        self._xp = _advance(self._xp, a, b, p_m)
        self._xa = _advance(self._xa, a, b, ay_m)
        self._since_restart += dt
        reason = self._sensor_fault(ay_m, p_m, dt)
        if reason is None and not kinematics_ok:
            reason = KINEMATICS
        if reason is None and self._since_restart < SETTLE:
            reason = "settling"
        _, p_f, dp_f, ddp_f = self._xp
        da_f = self._xa[2]
        self._excitation = fade * self._excitation + (1.0 - fade) * da_f * da_f
        if reason is None and self._excitation < threshold:
            reason = "too little excitation"
        self.frozen = reason
        if reason is not None:
            return
        # the regressor (-p_f', -p_f, a_f') and the target p_f'': sums written out
        r0, r1, r2 = -dp_f, -p_f, da_f
        s = self.sums
        s[0] = lam * s[0] + r0 * r0
        s[1] = lam * s[1] + r0 * r1
        s[2] = lam * s[2] + r0 * r2
        s[3] = lam * s[3] + r1 * r1
        s[4] = lam * s[4] + r1 * r2
        s[5] = lam * s[5] + r2 * r2
        s[6] = lam * s[6] + r0 * ddp_f
        s[7] = lam * s[7] + r1 * ddp_f
        s[8] = lam * s[8] + r2 * ddp_f
        s[9] = lam * s[9] + ddp_f * ddp_f
        s[10] = lam * s[10] + 1.0
        self.dt = dt
        self._carry_decay *= lam

    def _make_per_step(
        self, dt: float
    ) -> tuple[tuple[float, ...], tuple[float, ...], float, float, float]:
        """(filter Ad, Bd, excitation fade, forgetting factor, excitation threshold (m/s^3)^2)
        for a step of `dt` s."""
        a, b, _ = self._filter.matrices(dt)
        fade = math.exp(-dt / EXCITATION_MEMORY)
        lam = math.exp(-dt / self.config.adapt_memory)
        threshold = EXCITATION**2 * float(self._noise_terms(dt)[0][2, 2])
        return a, b, fade, lam, threshold

    def _sensor_fault(self, ay_m: float, p_m: float, dt: float) -> str | None:
        """A noisy or stuck sensor, from second differences of the raw samples."""
        previous, before = self._previous, self._before
        self._previous, self._before = (ay_m, p_m), previous
        if previous is None or before is None:
            return None
        (ay1, p1), (ay2, p2) = previous, before
        lam = math.exp(-dt / NOISE_MEMORY)
        # a white noise of sigma gives second differences of variance 6 sigma^2
        self._ay_noise = lam * self._ay_noise + (1 - lam) * (ay_m - 2 * ay1 + ay2) ** 2 / 6.0
        self._p_noise = lam * self._p_noise + (1 - lam) * (p_m - 2 * p1 + p2) ** 2 / 6.0
        moving = ay_m != ay1
        self._stuck = self._stuck + 1 if (p_m == p1 and moving) else 0
        c = self.config
        if self._stuck >= STUCK_SAMPLES:
            return STUCK_GYRO
        if self._ay_noise > (NOISE_LIMIT * c.sigma_ay) ** 2:
            return NOISY_ACCELEROMETER
        if self._p_noise > (NOISE_LIMIT * c.sigma_roll_rate) ** 2:
            return NOISY_GYRO
        return None

    # --- the estimate ----------------------------------------------------------------------

    def _noise_terms(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Per-sample noise contribution to (phi phi', phi y): subtracted from the sums."""
        if dt != self._noise_dt:
            c = self.config
            Wp = self._filter.noise(dt, c.sigma_roll_rate)
            Wa = self._filter.noise(dt, c.sigma_ay)
            self._Rn = np.array(
                [[Wp[1, 1], Wp[0, 1], 0.0], [Wp[0, 1], Wp[0, 0], 0.0], [0.0, 0.0, Wa[1, 1]]]
            )
            self._rn = np.array([-Wp[1, 2], -Wp[0, 2], 0.0])
            self._noise_dt = dt
        return self._Rn, self._rn

    def estimate(self) -> RollEstimate | None:
        """The model the sums determine, None while they do not.

        Evidence carried over from an earlier drive is dropped once this drive's own shows
        another car (`REFUTED` combined standard errors apart in any parameter): a load put
        on since, which the carried evidence would otherwise pull the estimate away from.
        """
        if self._carry is not None:
            self._check_carried()
        if self.sums[10] * self.dt < MIN_LEARNT and not self._carried:
            return None
        return self._solve(self.sums)

    def _check_carried(self) -> None:
        carried, weight = self._carry  # type: ignore[misc]
        decay = self._carry_decay
        own = [s - decay * c for s, c in zip(self.sums, carried, strict=True)]
        if own[10] * self.dt < MIN_LEARNT:
            return
        now, before = self._solve(own), self._solve(carried)
        if now is None or before is None:
            return
        # the carried evidence as it was known (its weight only widens today's estimate)
        before_rel = [r * math.sqrt(weight) for r in before.rel_std]
        apart = any(
            abs(math.log(a / b)) > REFUTED * math.hypot(ra, rb, m, m)
            for a, b, ra, rb, m in zip(
                (now.gain, now.w_n, now.zeta),
                (before.gain, before.w_n, before.zeta),
                now.rel_std,
                before_rel,
                MODEL_ERROR,
                strict=True,
            )
        )
        if apart:
            self.sums, self._carried, self._carry = own, False, None

    def _solve(self, s: list[float]) -> RollEstimate | None:
        """The bias-compensated least-squares model of sums `s` (None: not determined)."""
        dt, n = self.dt, s[10]
        if n <= 0:
            return None
        R = np.array([[s[0], s[1], s[2]], [s[1], s[3], s[4]], [s[2], s[4], s[5]]])
        r = np.array(s[6:9])
        Rn, rn = self._noise_terms(dt)
        Rc, rc = R - n * Rn, r - n * rn
        try:
            theta = np.linalg.solve(Rc, rc)
            information_inv = np.linalg.inv(Rc)
        except np.linalg.LinAlgError:
            return None
        c1, c2, d1 = (float(v) for v in theta)
        if not (c1 > 0 and c2 > 0 and d1 > 0):
            return None
        # residual variance of the regression, and the filter's correlation: about
        # 1 / (2 f dt) samples per independent one in a band limited to f
        residual = max(s[9] - 2 * float(theta @ r) + float(theta @ R @ theta), 0.0) / n
        correlation = 1.0 / (2.0 * self.config.adapt_bandwidth * dt)
        cov = information_inv * residual * correlation
        w_n = math.sqrt(c2)
        gain, zeta = d1 / c2, c1 / (2.0 * w_n)
        jacobians = (
            np.array([0.0, -d1 / c2**2, 1.0 / c2]) / gain,
            np.array([0.0, 0.5 / w_n, 0.0]) / w_n,
            np.array([0.5 / w_n, -0.25 * c1 / c2**1.5, 0.0]) / zeta,
        )
        rel = tuple(math.sqrt(max(float(g @ cov @ g), 0.0)) for g in jacobians)
        if not all(map(math.isfinite, rel)):
            return None
        return RollEstimate(gain, w_n, zeta, rel)  # type: ignore[arg-type]

    # --- persistence (the gateway writes it to a file) ----------------------------------

    def state(self) -> dict[str, object]:
        """What to keep across restarts: the learnt sums (plain floats)."""
        return {"sums": list(self.sums), "dt": self.dt}

    def restore(self, state: dict[str, object], weight: float = 1.0) -> None:
        """Continue from `state()` of an earlier run (ValueError if it is not one), its
        evidence counted `weight` times (the estimate is the same, its uncertainty wider)."""
        sums = state.get("sums")
        if not (
            isinstance(sums, list)
            and len(sums) == len(self.sums)
            and all(isinstance(v, int | float) and math.isfinite(v) for v in sums)
            and sums[10] >= 0
        ):
            raise ValueError("adaptation state: 'sums' must be 11 finite numbers")
        dt = state.get("dt")
        if not (isinstance(dt, int | float) and 0 < dt <= 1.0):
            raise ValueError("adaptation state: 'dt' must be a step in s, 0 < dt <= 1")
        self.dt = float(dt)
        self._carried = float(sums[10]) * self.dt >= MIN_LEARNT
        self.sums = [weight * float(v) for v in sums]
        # kept apart while it decays, to be dropped if this drive shows another car
        self._carry = (list(self.sums), weight) if self._carried and weight < 1 else None
        self._carry_decay = 1.0


MODEL_ERROR = (0.01, 0.06, 0.10)
"""Relative error of the regression's own (K, w_n, zeta) beyond its statistics: an
equation-error fit weighs the frequencies differently from an output-error one
(`rollcan calibrate`), and the plant is not exactly second order. On the reference cars'
linear drives the two differ by up to 0.5 %, 6 % and 5 %."""
REFUTED = 3.0
"""A configured parameter is refuted (the car has changed: a load, a trailer) when the
adapted one differs from it by this many combined standard errors."""


def configured_rel_std(calibrated: bool, config: EstimatorConfig) -> tuple[float, float, float]:
    """The vehicle file's roll model's relative uncertainty (K, w_n, zeta)."""
    if config.adapt_configured_rel_std is not None:
        return (config.adapt_configured_rel_std,) * 3
    return (0.05, 0.05, 0.05) if calibrated else (0.3, 0.3, 0.5)


@dataclass(frozen=True, slots=True)
class RollChoice:
    """The roll model to use: its coefficients, and which parameters are adapted."""

    coefficients: RollCoefficients
    adapted: tuple[bool, bool, bool]
    """(K, w_n, zeta) taken from the adaptation."""

    @property
    def any_adapted(self) -> bool:
        return any(self.adapted)

    def adapted_names(self) -> list[str]:
        """The adapted parameters' names, of "K", "w_n", "zeta"."""
        return [n for n, a in zip(("K", "w_n", "zeta"), self.adapted, strict=True) if a]

    def summary(self) -> dict[str, object]:
        """K (rad per m/s^2), w_n (rad/s), zeta, and which of them are adapted: the
        "roll_model" of a replay's summary.json."""
        gain, w_n, zeta = roll_parameters(self.coefficients)
        return {"K": gain, "w_n": w_n, "zeta": zeta, "adapted": self.adapted_names()}

    def describe(self) -> str:
        """One line for a log: where the model comes from, K in deg/g, w_n in Hz, zeta."""
        gain, w_n, zeta = roll_parameters(self.coefficients)
        names = self.adapted_names()
        source = f"adapted ({', '.join(names)})" if names else "the vehicle file's"
        return (
            f"{source}: K {math.degrees(gain) * G:.2f} deg/g, w_n "
            f"{w_n / (2 * math.pi):.2f} Hz, zeta {zeta:.3f}"
        )


def choose(
    configured: RollCoefficients,
    configured_rel: tuple[float, float, float],
    estimate: RollEstimate | None,
) -> RollChoice:
    """Per parameter, the adapted value where it is known better than the configured one
    (its statistical and model error together), or where the configured values are
    refuted; never outside `BANDS` around the configured values."""
    base = roll_parameters(configured)
    if estimate is None:
        return RollChoice(configured, (False, False, False))
    values = (estimate.gain, estimate.w_n, estimate.zeta)
    rel = tuple(math.hypot(s, m) for s, m in zip(estimate.rel_std, MODEL_ERROR, strict=True))
    inside = all(
        lo <= v / b <= hi for v, b, (lo, hi) in zip(values, base, BANDS.values(), strict=True)
    )
    if not inside:
        return RollChoice(configured, (False, False, False))
    refuted = any(
        abs(math.log(v / b)) > REFUTED * math.hypot(r, cr)
        for v, b, r, cr in zip(values, base, rel, configured_rel, strict=True)
    )
    use = tuple(refuted or r < cr for r, cr in zip(rel, configured_rel, strict=True))
    chosen = [v if u else b for v, b, u in zip(values, base, use, strict=True)]
    gain, w_n, zeta = chosen
    coefficients = RollCoefficients(d_r1=gain * w_n**2, c_r1=2.0 * zeta * w_n, c_r2=w_n**2)
    return RollChoice(coefficients, use)  # type: ignore[arg-type]


UNLOADED_REL_STD = 0.05
"""The largest relative standard error of an adapted roll gain that may stand for the car
unloaded (`UnloadedGain`)."""
UNLOADED_STEADY = (6, 0.02)
"""An adapted gain stands for the unloaded car only once this many consecutive estimates
(one per `adapt_apply_interval`, 5 s) agree within this relative spread: while the
regression moves from one car to another (a load put on), its estimate passes through
values that are neither."""
LOAD_DEAD_BAND = 0.10
"""A learnt gain this much (relative) above the unloaded car's is not yet read as a load:
estimates of one car from drive to drive scatter by a few per cent."""


DATA_SHEET_TOLERANCE = 1.4
"""A data sheet's roll gain is taken to be within this factor of the car's unloaded one (a
roll stiffness 25 % off gives 1.3): a gain first learnt further above it is a load on the
data sheet's car (a roof box gives 1.8-2.2 on the reference cars)."""


class UnloadedGain:
    """The roll gain of the car with nothing on it, rad/(m/s^2): what a load is judged by.

    A load only ever adds roll moment per g, and it is put on at a standstill; a data sheet
    can be off either way from the first metre. So the smallest gain the adaptation has
    known well (relative standard error <= `UNLOADED_REL_STD`) stands for the unloaded car,
    seeded by a calibrated vehicle file's (a calibration drive is made unloaded) and kept in
    the state file. A gain learnt later above it by more than `LOAD_DEAD_BAND` is a load;
    the same gain learnt from the first drive on is the vehicle file's error, not a load,
    unless it is more than `DATA_SHEET_TOLERANCE` times a data sheet's: the data sheet's
    gain is then assumed for the unloaded car (`assumed`, kept as such in the state file),
    until a drive within the tolerance shows the car unloaded.
    """

    def __init__(self, calibrated_gain: float | None, sheet_gain: float | None = None) -> None:
        self.gain = calibrated_gain
        """rad/(m/s^2); None: not yet known (a data sheet, nothing learnt)."""
        self.assumed = False
        """The gain is the data sheet's, assumed for a car first learnt loaded."""
        self._sheet = sheet_gain
        self._recent: deque[float] = deque(maxlen=UNLOADED_STEADY[0])

    def observe(self, estimate: RollEstimate | None) -> None:
        """Take a well-known, steady adapted gain lower than the unloaded one as the
        unloaded one (None: no estimate to go by, which breaks the run of steady ones)."""
        if estimate is None or estimate.rel_std[0] > UNLOADED_REL_STD:
            self._recent.clear()
            return
        self._recent.append(estimate.gain)
        count, spread = UNLOADED_STEADY
        if len(self._recent) < count or max(self._recent) > (1.0 + spread) * min(self._recent):
            return
        plausible = self._sheet is None or estimate.gain <= DATA_SHEET_TOLERANCE * self._sheet
        if self.gain is None and not plausible:
            self.gain, self.assumed = self._sheet, True
        elif self.gain is None or estimate.gain < self.gain or (self.assumed and plausible):
            self.gain, self.assumed = estimate.gain, False

    def load_ratio(self, gain: float) -> float:
        """`gain` over the unloaded car's where that shows a load (beyond the dead band);
        1 otherwise, and while the unloaded car is not known."""
        if self.gain is None:
            return 1.0
        ratio = gain / self.gain
        return ratio if ratio > 1.0 + LOAD_DEAD_BAND else 1.0


class StraightBias:
    """The accelerometer's bias as straight driving shows it: the mean of the samples `add`
    is given (m/s^2: a_y,m less v_x r and g sin(phi) where the yaw gyro's bias is known,
    a_y,m alone otherwise) while driving straight, over the last `MEMORY` s of it. Of
    a_y,m alone the mean was 0.005 m/s^2 for a bias of 0.05 on a drive whose a_y only
    passes through zero (a 0.2 Hz sine)."""

    MEMORY = 300.0
    """s of straight driving remembered."""

    def __init__(self) -> None:
        self.mean = 0.0
        self.seconds = 0.0
        """s of straight driving in the mean (forgetting-weighted)."""

    def add(self, ay_m: float, dt: float) -> None:
        lam = math.exp(-dt / self.MEMORY)
        self.seconds = lam * self.seconds + dt
        self.mean += (ay_m - self.mean) * dt / self.seconds

    def variance(self, config: EstimatorConfig) -> float:
        """(m/s^2)^2: the mean's; the road's camber and bank (`straight_ay_sigma`) do not
        average out, the sensor noise does (about one independent sample a step)."""
        if self.seconds <= 0.0:
            return math.inf
        samples = self.seconds / 0.01
        return config.straight_ay_sigma**2 + config.sigma_ay**2 / samples

    def restore(self, mean: float, variance: float, config: EstimatorConfig) -> None:
        """Continue from an earlier run's mean and variance."""
        excess = variance - config.straight_ay_sigma**2
        self.mean = mean
        self.seconds = 0.01 * config.sigma_ay**2 / excess if excess > 0 else self.MEMORY
