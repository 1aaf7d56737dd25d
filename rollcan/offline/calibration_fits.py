"""Output-error fits behind `rollcan calibrate`: the 1-DOF roll model and the 3-DOF model.

Both simulate the exact ZOH-discretised model (rollcan.estimation) from the measured
inputs and fit its parameters with `scipy.optimize.least_squares` to the measured outputs,
with the sensor biases as nuisance parameters. Model parameters are fitted as logarithms,
so they stay positive and their standard errors are relative ones.

The roll model is fitted in the parametrisation a drive determines: the roll gain
K = d_r1 / c_r2, the natural frequency w_n = sqrt(c_r2) and the damping ratio
zeta = c_r1 / (2 w_n). A linear drive fixes K tightly; w_n and zeta only as far as it
excites the body near its roll resonance. So the fit is a maximum a posteriori one: the
base vehicle's values (its data sheet) are a Gaussian prior on each log-parameter
(`PRIOR_REL_SIGMA`), and each fitted coefficient reports its standard error from the data
alone, from data and prior together, and which of the two set it (`Coefficient`). The
cornering stiffnesses C_f, C_r are fitted the same way.

Measured and simulated signals are low-passed alike (zero phase) to the band the driving
excites. This matters for the roll fit: its input a_y,m is itself noisy, and without the
filter the fit shrinks the model's gain wherever that input is mostly noise (an
errors-in-variables bias: on the reference simulator d_r1 came out 45 % low).
"""

from __future__ import annotations

import math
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


PRIOR_REL_SIGMA = {"K": 0.3, "w_n": 0.3, "zeta": 0.5, "C_f": 0.3, "C_r": 0.3}
"""Relative 1-sigma width of the data-sheet prior on each fitted model parameter: what a
data sheet leaves open about a real car (tyre compliance, bushings, damper spread)."""


@dataclass(frozen=True)
class Coefficient:
    """One fitted model parameter.

    rel_std_err: relative standard error with data and prior together (what the value is
    known to); data_rel_std_err: from the data alone (inf when the data cannot tell);
    prior_rel_std: the prior's relative width. `source` is "data" when the data alone pin
    the value more tightly than the prior does, else "prior".
    """

    value: float
    rel_std_err: float
    data_rel_std_err: float
    prior_rel_std: float

    @property
    def source(self) -> str:
        return "data" if self.data_rel_std_err < self.prior_rel_std else "prior"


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
    coefficients: dict[str, Coefficient] = field(default_factory=dict)
    """The model parameters with their standard errors and what set them."""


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


def roll_coefficients_of(gain: float, w_n: float, zeta: float) -> RollCoefficients:
    """d_r1, c_r1, c_r2 of eq. (6) from roll gain (rad per m/s^2), w_n (rad/s) and zeta."""
    return RollCoefficients(d_r1=gain * w_n**2, c_r1=2.0 * zeta * w_n, c_r2=w_n**2)


def fit_roll(
    ay_m: np.ndarray,
    roll_rate: np.ndarray,
    mask: np.ndarray,
    dt: float,
    prior: RollCoefficients,
    cutoff: float,
) -> RollFit:
    """Fit K, w_n, zeta (eq. 6) and the roll-gyro bias: simulated p vs measured p_m.

    ay_m m/s^2 and roll_rate rad/s per step of `dt` s; `mask` selects the fitted samples;
    `cutoff` Hz is the common low-pass; `prior` holds the data-sheet coefficients.
    """
    u = lowpass(ay_m, cutoff, dt)
    y = lowpass(roll_rate, cutoff, dt)[mask]
    names = ("K", "w_n", "zeta")
    start = (prior.roll_gain, math.sqrt(prior.c_r2), prior.c_r1 / (2.0 * math.sqrt(prior.c_r2)))

    def residual(theta: np.ndarray) -> np.ndarray:
        c = roll_coefficients_of(*np.exp(theta[:3]))
        return simulate_roll_rate(c, u, dt)[mask] + theta[3] - y

    fit = _map_fit(
        residual,
        np.r_[np.log(start), 0.0],
        np.array([PRIOR_REL_SIGMA[n] for n in names] + [math.inf]),
        [len(y)],
        x_scale=np.array([1.0, 1.0, 1.0, 1e-3]),
    )
    gain, w_n, zeta = (float(v) for v in np.exp(fit.theta[:3]))
    coefficients = roll_coefficients_of(gain, w_n, zeta)
    report = FitReport(
        name="1-DOF roll, eq. (6): a_y,m -> p",
        params={
            "K": gain,
            "w_n": w_n,
            "zeta": zeta,
            "d_r1": coefficients.d_r1,
            "c_r1": coefficients.c_r1,
            "c_r2": coefficients.c_r2,
            "roll_rate_bias": float(fit.theta[3]),
        },
        rel_std_err={n: fit.posterior_std[i] for i, n in enumerate(names)},
        abs_std_err={"roll_rate_bias": fit.posterior_std[3]},
        r2={"roll_rate": _r2(fit.residual, y)},
        nrms={"roll_rate": _nrms(fit.residual, y)},
        n_samples=int(mask.sum()),
        correlation_factor=fit.factor,
        condition=fit.condition,
        nfev=fit.nfev,
        coefficients=fit.coefficients(names, np.exp(fit.theta[:3])),
    )
    return RollFit(coefficients, float(fit.theta[3]), report)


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
    reference_speed: float = math.nan
    """m/s, the median fitted speed, at which `yaw_gain_rel_std_err` is taken."""
    yaw_gain_rel_std_err: float = math.inf
    """Relative standard error, from the data alone, of the steady-state yaw-rate gain
    r / delta_f = v / (L + K_us v^2) at `reference_speed`: what a drive determines of the
    cornering stiffnesses, whose individual values trade off against each other."""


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
    m = int(mask.sum())
    fit = _map_fit(
        residual,
        np.zeros(4),
        np.array([PRIOR_REL_SIGMA["C_f"], PRIOR_REL_SIGMA["C_r"], math.inf, math.inf]),
        [m, m],
        x_scale=np.array([0.1, 0.1, 1e-3, 1e-2]),
        diff_step=1e-4,
    )
    res_r, res_a = fit.residual[:m] * r_scale, fit.residual[m:] * a_scale
    c_f, c_r = (
        float(v) for v in (vehicle.C_f * np.exp(fit.theta[0]), vehicle.C_r * np.exp(fit.theta[1]))
    )
    std = fit.posterior_std
    report = FitReport(
        name="3-DOF yaw-roll: delta_f, v_x -> r_m, a_y,m",
        params={
            "C_f": c_f,
            "C_r": c_r,
            "yaw_rate_bias": float(fit.theta[2]),
            "lat_accel_bias": float(fit.theta[3]),
        },
        rel_std_err={"C_f": std[0], "C_r": std[1]},
        abs_std_err={"yaw_rate_bias": std[2], "lat_accel_bias": std[3]},
        r2={"yaw_rate": _r2(res_r, r_meas), "ay_m": _r2(res_a, a_meas)},
        nrms={"yaw_rate": _nrms(res_r, r_meas), "ay_m": _nrms(res_a, a_meas)},
        n_samples=m,
        correlation_factor=fit.factor,
        condition=fit.condition,
        nfev=fit.nfev,
        coefficients=fit.coefficients(("C_f", "C_r"), np.array([c_f, c_r])),
    )
    yaw_gain = _yaw_gain_std(vehicle, fit, float(np.median(vx[mask])))
    return CorneringFit(c_f, c_r, float(fit.theta[2]), float(fit.theta[3]), report, *yaw_gain)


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


@dataclass(frozen=True)
class _MapFit:
    """What `_map_fit` found (log-parameters and nuisances in `theta`)."""

    theta: np.ndarray
    residual: np.ndarray
    posterior_std: list[float]
    data_std: list[float]
    prior_sigma: np.ndarray
    factor: float
    condition: float
    nfev: int
    data_cov: np.ndarray

    def coefficients(self, names: tuple[str, ...], values: np.ndarray) -> dict[str, Coefficient]:
        """The first len(names) parameters as Coefficients (they are log-parameters)."""
        return {
            n: Coefficient(
                float(values[i]),
                self.posterior_std[i],
                self.data_std[i],
                float(self.prior_sigma[i]),
            )
            for i, n in enumerate(names)
        }


def _map_fit(
    residual: Callable[[np.ndarray], np.ndarray],
    theta0: np.ndarray,
    prior_sigma: np.ndarray,
    channels: list[int],
    **least_squares_options: object,
) -> _MapFit:
    """Maximum a posteriori fit: the data residuals plus a Gaussian prior at `theta0`.

    `prior_sigma` per parameter (inf: no prior, a nuisance); `channels` the lengths of the
    residual's channels (for their correlation factors). First a fit to the data alone
    gives the residual's variance s^2 (and the correlation factor f of the band-limited
    residual, see FitReport); then the data, weighted by 1 / (s sqrt f), and the prior are
    fitted together. Standard errors: data alone s^2 f (J'J)^-1, with the prior
    (J'J / (s^2 f) + diag(1 / sigma^2))^-1.
    """
    has_prior = np.isfinite(prior_sigma)
    data_only = least_squares(residual, theta0, **least_squares_options)
    scale = _noise_scale(data_only.fun, len(theta0), channels)

    def augmented(theta: np.ndarray) -> np.ndarray:
        prior = (theta - theta0)[has_prior] / prior_sigma[has_prior]
        return np.r_[residual(theta) / scale, prior]

    sol = least_squares(augmented, data_only.x, **least_squares_options)
    n = sum(channels)
    fun = sol.fun[:n] * scale
    jac = sol.jac[:n] * scale  # the data residual's own Jacobian
    scale2 = _noise_scale(fun, len(theta0), channels) ** 2
    information = jac.T @ jac / scale2
    norms = np.linalg.norm(jac, axis=0)
    condition = float(np.linalg.cond(jac / np.where(norms > 0, norms, 1.0)))
    prior_information = np.diag(
        np.where(has_prior, 1.0 / np.where(has_prior, prior_sigma, 1.0) ** 2, 0.0)
    )
    posterior = _inverse(information + prior_information)
    data_cov = _inverse(information)
    return _MapFit(
        theta=sol.x,
        residual=fun,
        posterior_std=_stds(posterior),
        data_std=_stds(data_cov),
        prior_sigma=prior_sigma,
        factor=max(_correlation_factor(r) for r in np.split(fun, np.cumsum(channels)[:-1])),
        condition=condition,
        nfev=int(data_only.nfev + sol.nfev),
        data_cov=data_cov,
    )


def _noise_scale(fun: np.ndarray, p: int, channels: list[int]) -> float:
    """s sqrt(f): the residual's standard deviation times the root of its correlation
    factor (the largest of its channels'); 1e-12 at least."""
    s2 = float(fun @ fun) / max(len(fun) - p, 1)
    factor = max(_correlation_factor(r) for r in np.split(fun, np.cumsum(channels)[:-1]))
    return max(math.sqrt(s2 * factor), 1e-12)


def _inverse(matrix: np.ndarray) -> np.ndarray:
    """The inverse, or inf on the diagonal where `matrix` is singular."""
    try:
        inv = np.linalg.inv(matrix)
    except np.linalg.LinAlgError:
        return np.diag(np.full(len(matrix), np.inf))
    if not np.all(np.isfinite(inv)) or np.any(np.diag(inv) < 0):
        return np.diag(np.full(len(matrix), np.inf))
    return inv


def _stds(cov: np.ndarray) -> list[float]:
    return [float(v) for v in np.sqrt(np.clip(np.diag(cov), 0.0, None))]


def _yaw_gain_std(vehicle: VehicleParams, fit: _MapFit, speed: float) -> tuple[float, float]:
    """(speed, data-alone relative standard error of the yaw-rate gain at that speed)."""

    def gain(theta: np.ndarray) -> float:
        v = replace(
            vehicle, C_f=vehicle.C_f * math.exp(theta[0]), C_r=vehicle.C_r * math.exp(theta[1])
        )
        return speed / (v.wheelbase + v.understeer_gradient() * speed**2)

    step = 1e-6
    grad = np.zeros(len(fit.theta))
    for i in (0, 1):
        hi, lo = fit.theta.copy(), fit.theta.copy()
        hi[i] += step
        lo[i] -= step
        grad[i] = (gain(hi) - gain(lo)) / (2 * step * abs(gain(fit.theta)))
    variance = float(grad @ fit.data_cov @ grad) if np.all(np.isfinite(fit.data_cov)) else math.inf
    return speed, math.sqrt(max(variance, 0.0))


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
