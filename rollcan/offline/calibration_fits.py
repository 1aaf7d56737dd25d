"""Output-error fits behind `rollcan calibrate`: the 1-DOF roll model and the 3-DOF model.

Both simulate the exact ZOH-discretised model (rollcan.estimation) from the measured
inputs and fit its parameters with `scipy.optimize.least_squares` to the measured outputs,
with the sensor biases as nuisance parameters. Model parameters are fitted as logarithms,
so they stay positive and their standard errors are relative ones.

Measured and simulated signals are low-passed alike (zero phase) to the band the driving
excites. This matters for the roll fit: its input a_y,m is itself noisy, and without the
filter the fit shrinks the model's gain wherever that input is mostly noise (an
errors-in-variables bias: on the reference simulator d_r1 came out 45 % low).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.optimize import least_squares
from scipy.signal import butter, lfilter, sosfiltfilt, ss2tf, welch

from rollcan.estimation.discretize import zoh
from rollcan.estimation.roll_1dof import roll_matrices
from rollcan.estimation.yaw_roll_model import yaw_roll_matrices
from rollcan.vehicle import G, RollCoefficients, VehicleParams

VX_QUANTUM = 0.1
"""m/s: the 3-DOF simulation discretises once per quantum of v_x (as E1/E3 do)."""
VX_FLOOR = 2.0
"""m/s: v_x below this is simulated at it (the 3-DOF model degenerates as v_x -> 0)."""


@dataclass(frozen=True)
class FitReport:
    """Quality of one fit.

    params: fitted values (SI units). rel_std_err: standard error / value of the model
    parameters; abs_std_err: standard errors of the bias parameters (their units).
    r2 and nrms per output channel: 1 - SSR/SST and RMS residual / std of the measurement,
    both on the band-limited signals. The standard errors come from the Jacobian and are
    inflated by `correlation_factor` (1 + 2 sum of the residual's autocorrelation), since
    band-limited residuals are far from independent from one 10 ms sample to the next.
    """

    name: str
    params: dict[str, float]
    rel_std_err: dict[str, float]
    abs_std_err: dict[str, float]
    r2: dict[str, float]
    nrms: dict[str, float]
    n_samples: int
    correlation_factor: float
    condition: float
    nfev: int
    extra: dict[str, float] = field(default_factory=dict)


def lowpass(x: np.ndarray, cutoff: float, dt: float) -> np.ndarray:
    """Zero-phase 4th-order Butterworth low-pass (applied forwards and backwards), cutoff Hz."""
    sos = butter(4, cutoff * 2.0 * dt, output="sos")
    return sosfiltfilt(sos, x)


def excitation_bandwidth(ay_m: np.ndarray, dt: float) -> float:
    """Frequency below which 99 % of a_y,m's power above the white-noise floor lies, Hz.

    The floor is the median power spectral density between 10 and 40 Hz, where driving
    puts next to nothing and the accelerometer's own noise dominates.
    """
    fs = 1.0 / dt
    f, psd = welch(ay_m - np.mean(ay_m), fs=fs, nperseg=min(len(ay_m), 4096))
    band = (f >= 10.0) & (f <= min(40.0, 0.45 * fs))
    floor = float(np.median(psd[band])) if band.any() else 0.0
    signal = np.clip(psd - floor, 0.0, None)
    total = float(signal.sum())
    if total <= 0.0:
        return 0.0
    return float(f[np.searchsorted(np.cumsum(signal) / total, 0.99)])


# --- 1-DOF roll model, eq. (6) ----------------------------------------------------------


@dataclass(frozen=True)
class RollFit:
    """Result of `fit_roll`: coefficients, roll-gyro bias rad/s, and the fit's quality."""

    coefficients: RollCoefficients
    roll_rate_bias: float
    report: FitReport


def simulate_roll_rate(c: RollCoefficients, ay_m: np.ndarray, dt: float) -> np.ndarray:
    """Roll rate p (rad/s) of eq. (6) from rest, driven by a_y,m (m/s^2) held over each step."""
    A, B = roll_matrices(c)
    Ad, Bd = zoh(A, B, dt)
    num, den = ss2tf(Ad, Bd, np.array([[0.0, 1.0]]), np.zeros((1, 1)))
    return lfilter(num[0], den, ay_m)


def fit_roll(
    ay_m: np.ndarray,
    roll_rate: np.ndarray,
    mask: np.ndarray,
    dt: float,
    start: RollCoefficients,
    cutoff: float,
) -> RollFit:
    """Fit d_r1, c_r1, c_r2 and the roll-gyro bias: simulated p vs measured p_m.

    ay_m m/s^2 and roll_rate rad/s per step of `dt` s; `mask` selects the fitted samples;
    `cutoff` Hz is the common low-pass; `start` the initial guess.
    """
    u = lowpass(ay_m, cutoff, dt)
    y = lowpass(roll_rate, cutoff, dt)[mask]

    def residual(theta: np.ndarray) -> np.ndarray:
        c = RollCoefficients(*np.exp(theta[:3]))
        return simulate_roll_rate(c, u, dt)[mask] + theta[3] - y

    theta0 = np.r_[np.log([start.d_r1, start.c_r1, start.c_r2]), 0.0]
    sol = least_squares(residual, theta0, x_scale=np.array([1.0, 1.0, 1.0, 1e-3]))
    coefficients = RollCoefficients(*(float(v) for v in np.exp(sol.x[:3])))
    std, factor, condition = _standard_errors(sol.jac, [sol.fun])
    report = FitReport(
        name="1-DOF roll, eq. (6): a_y,m -> p",
        params={
            "d_r1": coefficients.d_r1,
            "c_r1": coefficients.c_r1,
            "c_r2": coefficients.c_r2,
            "roll_rate_bias": float(sol.x[3]),
        },
        rel_std_err={"d_r1": std[0], "c_r1": std[1], "c_r2": std[2]},
        abs_std_err={"roll_rate_bias": std[3]},
        r2={"roll_rate": _r2(sol.fun, y)},
        nrms={"roll_rate": _nrms(sol.fun, y)},
        n_samples=int(mask.sum()),
        correlation_factor=factor,
        condition=condition,
        nfev=int(sol.nfev),
    )
    return RollFit(coefficients, float(sol.x[3]), report)


# --- 3-DOF yaw-roll model: cornering stiffnesses ----------------------------------------


@dataclass(frozen=True)
class CorneringFit:
    """Result of `fit_cornering`: C_f, C_r N/rad, yaw-gyro bias rad/s, accelerometer bias
    m/s^2, and the fit's quality."""

    C_f: float
    C_r: float
    yaw_rate_bias: float
    lat_accel_bias: float
    report: FitReport


def simulate_yaw_roll(
    v: VehicleParams, delta_f: np.ndarray, vx: np.ndarray, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """The 3-DOF model from rest, driven by delta_f (rad) at speed vx(t) (m/s), per step dt s.

    Returns what the body-fixed sensors would read without bias or noise: the yaw gyro,
    r cos(phi) (rad/s), and the lateral accelerometer at the sprung-mass CG,
    (dv_y/dt + r v_x - h_s dp/dt) cos(phi) + g sin(phi) (m/s^2).
    """
    q = np.maximum(np.round(vx / VX_QUANTUM), round(VX_FLOOR / VX_QUANTUM)).astype(int)
    models = {}
    for k in np.unique(q):
        A, B = yaw_roll_matrices(v, k * VX_QUANTUM)
        Ad, Bd = zoh(A, B, dt)
        models[k] = (Ad, Bd[:, 0], A, B[:, 0])
    n = len(delta_f)
    x = np.zeros(4)
    states = np.empty((n, 4))
    rates = np.empty((n, 4))
    for i in range(n):
        Ad, Bd, A, B = models[q[i]]
        states[i] = x
        rates[i] = A @ x + B * delta_f[i]
        x = Ad @ x + Bd * delta_f[i]
    r, phi = states[:, 1], states[:, 2]
    ay = rates[:, 0] + q * VX_QUANTUM * r - v.h_s * rates[:, 3]
    return r * np.cos(phi), ay * np.cos(phi) + G * np.sin(phi)


def fit_cornering(
    delta_f: np.ndarray,
    vx: np.ndarray,
    yaw_rate: np.ndarray,
    ay_m: np.ndarray,
    mask: np.ndarray,
    dt: float,
    vehicle: VehicleParams,
    cutoff: float,
) -> CorneringFit:
    """Fit C_f, C_r and the yaw-gyro and accelerometer biases of the 3-DOF model.

    Inputs: delta_f rad and vx m/s per step of `dt` s. Outputs matched: yaw_rate rad/s and
    ay_m m/s^2, both low-passed at `cutoff` Hz, each weighted by 1 / its standard deviation.
    The other parameters (masses, inertias, roll stiffness and damping) stay as in `vehicle`.
    """
    r_meas = lowpass(yaw_rate, cutoff, dt)[mask]
    a_meas = lowpass(ay_m, cutoff, dt)[mask]
    r_scale, a_scale = float(np.std(r_meas)), float(np.std(a_meas))
    simulate = _cached(
        lambda cf, cr: simulate_yaw_roll(replace(vehicle, C_f=cf, C_r=cr), delta_f, vx, dt)
    )

    def outputs(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        r, a = simulate(vehicle.C_f * np.exp(theta[0]), vehicle.C_r * np.exp(theta[1]))
        return lowpass(r, cutoff, dt)[mask] + theta[2], lowpass(a, cutoff, dt)[mask] + theta[3]

    def residual(theta: np.ndarray) -> np.ndarray:
        r, a = outputs(theta)
        return np.r_[(r - r_meas) / r_scale, (a - a_meas) / a_scale]

    # the biases only shift the outputs: perturbing them reuses the cached simulation
    sol = least_squares(
        residual, np.zeros(4), x_scale=np.array([0.1, 0.1, 1e-3, 1e-2]), diff_step=1e-4
    )
    m = int(mask.sum())
    res_r, res_a = sol.fun[:m] * r_scale, sol.fun[m:] * a_scale
    std, factor, condition = _standard_errors(sol.jac, [sol.fun[:m], sol.fun[m:]])
    c_f, c_r = (float(v) for v in (vehicle.C_f * np.exp(sol.x[0]), vehicle.C_r * np.exp(sol.x[1])))
    report = FitReport(
        name="3-DOF yaw-roll: delta_f, v_x -> r_m, a_y,m",
        params={
            "C_f": c_f,
            "C_r": c_r,
            "yaw_rate_bias": float(sol.x[2]),
            "lat_accel_bias": float(sol.x[3]),
        },
        rel_std_err={"C_f": std[0], "C_r": std[1]},
        abs_std_err={"yaw_rate_bias": std[2], "lat_accel_bias": std[3]},
        r2={"yaw_rate": _r2(res_r, r_meas), "ay_m": _r2(res_a, a_meas)},
        nrms={"yaw_rate": _nrms(res_r, r_meas), "ay_m": _nrms(res_a, a_meas)},
        n_samples=m,
        correlation_factor=factor,
        condition=condition,
        nfev=int(sol.nfev),
    )
    return CorneringFit(c_f, c_r, float(sol.x[2]), float(sol.x[3]), report)


# --- helpers ----------------------------------------------------------------------------


def _cached(
    fn: Callable[[float, float], tuple[np.ndarray, np.ndarray]],
) -> Callable[[float, float], tuple[np.ndarray, np.ndarray]]:
    """`fn` remembering its last call (least_squares perturbs one parameter at a time)."""
    last: dict[tuple[float, float], tuple[np.ndarray, np.ndarray]] = {}

    def call(a: float, b: float) -> tuple[np.ndarray, np.ndarray]:
        key = (float(a), float(b))
        if key not in last:
            last.clear()
            last[key] = fn(*key)
        return last[key]

    return call


def _standard_errors(
    jac: np.ndarray, residuals: list[np.ndarray]
) -> tuple[list[float], float, float]:
    """(standard errors of the fitted parameters, correlation factor, condition number).

    Covariance = s^2 (J^T J)^-1 with s^2 = SSR / (N - p), times the largest correlation
    factor of the residual channels. The condition number is that of J with unit columns.
    """
    n, p = jac.shape
    ssr = float(sum(r @ r for r in residuals))
    factor = max(_correlation_factor(r) for r in residuals)
    norms = np.linalg.norm(jac, axis=0)
    condition = float(np.linalg.cond(jac / np.where(norms > 0, norms, 1.0)))
    try:
        cov = np.linalg.inv(jac.T @ jac) * ssr / max(n - p, 1) * factor
        std = [float(s) for s in np.sqrt(np.clip(np.diag(cov), 0.0, None))]
    except np.linalg.LinAlgError:
        std = [float("inf")] * p
    return std, factor, condition


def _correlation_factor(r: np.ndarray) -> float:
    """1 + 2 sum of the autocorrelation of `r` up to its first zero crossing (>= 1).

    N / factor is the effective number of independent samples in `r`.
    """
    r = r - np.mean(r)
    n = len(r)
    if n < 2 or not np.any(r):
        return 1.0
    spectrum = np.fft.rfft(r, 2 * n)
    acf = np.fft.irfft(spectrum * np.conj(spectrum))[:n]
    acf /= acf[0]
    below = np.nonzero(acf <= 0.0)[0]
    stop = int(below[0]) if len(below) else n
    return float(max(1.0, 1.0 + 2.0 * acf[1:stop].sum()))


def _r2(residual: np.ndarray, measured: np.ndarray) -> float:
    sst = float(np.sum((measured - np.mean(measured)) ** 2))
    return 1.0 - float(residual @ residual) / sst if sst > 0 else float("nan")


def _nrms(residual: np.ndarray, measured: np.ndarray) -> float:
    std = float(np.std(measured))
    return float(np.sqrt(np.mean(residual**2))) / std if std > 0 else float("inf")
