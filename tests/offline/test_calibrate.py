"""rollcan calibrate on the reference simulator: real logs, truth from the plant.

The linear drive is simulated once and kept in pytest's cache, keyed by the simulator's
sources, so later runs only replay and fit. The sensor noise seed changes only the noise,
so seed 1 (calibration) and seed 2 (evaluation) are the same drive measured with
independent noise. The calibrations on it are `slow`; the refusals run on the straight run.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from rollcan.cli import main
from rollcan.gateway.config import GatewayConfig, load_config
from rollcan.offline.calibrate import (
    EDGE,
    GUARD,
    LINEAR_LIMIT,
    CalibrationRefused,
    CalibrationResult,
    calibrate,
    fit_masks,
)
from rollcan.offline.calibration_data import CalibrationData
from rollcan.offline.calibration_fits import fit_roll, roll_coefficients_of, simulate_roll_rate
from rollcan.offline.replay import replay
from rollcan.sim.scenarios import ScenarioRun, write_scenario
from rollcan.sim.sensors import SensorModel
from rollcan.vehicle import VehicleParams, load_vehicle, vehicle_to_toml
from tests.sim_cache import sim_key


@pytest.fixture(scope="session")
def logs(
    request: pytest.FixtureRequest, plant_run: Callable[[str], ScenarioRun]
) -> dict[str, Path]:
    """Log paths (truth CSV beside): linear seed 1 and 2, and the dlc and fishhook
    scenarios."""
    root = request.config.cache.mkdir(f"rollcan-calibrate-{sim_key()}")
    paths = {
        "linear1": root / "linear1" / "linear.log",
        "linear2": root / "linear2" / "linear.log",
        "dlc": root / "dlc" / "dlc.log",
        "fishhook": root / "fishhook" / "fishhook.log",
    }
    if not all(p.is_file() for p in paths.values()):
        linear = plant_run("linear")  # one plant run; only the sensor samples differ
        write_scenario(linear, paths["linear1"].parent, 1)
        write_scenario(linear, paths["linear2"].parent, 2)
        for name in ("dlc", "fishhook"):
            write_scenario(plant_run(name), paths[name].parent, 1)
    return paths


SPRINGS_ONLY = dataclasses.replace(
    VehicleParams(), name="springs only", k_phi=129918.0, c_phi=6281.0
)
"""A poor data sheet: the Vanagon with its tyres' compliance left out (roll gain 20 % low,
damping 55 % high). The calibration starts from it, so it must find the plant's values
from the data, and the errors below compare against it."""


@pytest.fixture(scope="session")
def calibrated(logs: dict[str, Path]) -> CalibrationResult:
    return calibrate(logs["linear1"], base_vehicle=SPRINGS_ONLY)


def _fixed_models(vehicle: VehicleParams) -> GatewayConfig:
    """The default config with `vehicle` and the roll model kept as it is: what the
    calibration alone does, without the online adaptation."""
    base = load_config(None)
    return dataclasses.replace(
        base, vehicle=vehicle, estimator=dataclasses.replace(base.estimator, adapt=False)
    )


def _truth(log: Path) -> np.ndarray:
    return np.genfromtxt(log.with_suffix(".truth.csv"), delimiter=",", names=True)


def _rms_errors(log: Path, config: GatewayConfig, out: Path, skip: float = 2.0) -> dict[str, float]:
    """RMS error vs truth of E4, E2 roll (deg) and E1 yaw rate (deg/s), after `skip` s."""
    replay(log, out, config, progress=None)
    est = np.genfromtxt(out / "estimates.csv", delimiter=",", names=True)
    truth = _truth(log)
    keep = est["t"] >= skip

    def rms(column: str, truth_column: str) -> float:
        ref = np.interp(est["t"][keep], truth["t"], truth[truth_column])
        return math.degrees(float(np.sqrt(np.mean((est[column][keep] - ref) ** 2))))

    return {
        "E4_phi": rms("E4_phi", "phi"),
        "E2_phi": rms("E2_phi", "phi"),
        "E1_r": rms("E1_r", "r"),
    }


@pytest.fixture(scope="session")
def errors(
    logs: dict[str, Path], calibrated: CalibrationResult, tmp_path_factory: pytest.TempPathFactory
) -> dict[str, dict[str, float]]:
    """Errors on the separate log (seed 2) with the nominal and the calibrated vehicle."""
    base = _fixed_models(SPRINGS_ONLY)
    out = tmp_path_factory.mktemp("replays")
    return {
        "nominal": _rms_errors(logs["linear2"], base, out / "nominal"),
        "calibrated": _rms_errors(
            logs["linear2"], dataclasses.replace(base, vehicle=calibrated.vehicle), out / "cal"
        ),
    }


@pytest.mark.slow  # a calibration on the 100 s linear drive
def test_roll_gain_matches_the_plants_effective_gain(
    logs: dict[str, Path], calibrated: CalibrationResult
) -> None:
    truth = _truth(logs["linear1"])
    # the plant's effective gain: least-squares phi = g a_y,m over the noise-free truth
    gain = float(np.linalg.lstsq(truth["ay_m"][:, None], truth["phi"], rcond=None)[0][0])
    nominal = SPRINGS_ONLY.roll_coefficients().roll_gain
    assert calibrated.coefficients.roll_gain == pytest.approx(gain, rel=0.05)
    assert calibrated.roll.report.coefficients["K"].source == "data"
    # and the base vehicle's gain is not (else this test would prove nothing)
    assert abs(nominal / gain - 1.0) > 0.15


@pytest.mark.slow  # a calibration on the 100 s linear drive
def test_fit_quality_and_sensor_biases(calibrated: CalibrationResult) -> None:
    roll, corner = calibrated.roll.report, calibrated.cornering.report
    assert roll.r2["roll_rate"] > 0.99
    assert min(corner.r2.values()) > 0.95
    assert max(roll.rel_std_err.values()) < 0.05
    assert max(corner.rel_std_err.values()) < 0.05
    assert calibrated.cornering.yaw_gain_rel_std_err < 0.05
    # the nuisance parameters find the simulated sensor biases (SensorModel defaults)
    sensors = SensorModel()
    roll_bias = math.degrees(calibrated.roll.roll_rate_bias)
    assert roll_bias == pytest.approx(sensors.roll_bias, abs=0.03)
    assert math.degrees(calibrated.cornering.yaw_rate_bias) == pytest.approx(
        sensors.yaw_bias, abs=0.1
    )
    # the derived physical values are consistent with the coefficients
    c = calibrated.coefficients
    assert calibrated.k_phi / calibrated.I_eq == pytest.approx(c.c_r2)
    assert calibrated.c_phi / calibrated.I_eq == pytest.approx(c.c_r1)


@pytest.mark.slow  # a calibration on the 100 s linear drive
def test_calibrated_roll_model_is_several_times_better_on_a_separate_log(
    errors: dict[str, dict[str, float]],
) -> None:
    nominal, cal = errors["nominal"], errors["calibrated"]
    # observed on this simulator: E4 0.172 -> 0.036 deg (4.8x); E2 0.152 -> 0.122 deg
    assert cal["E4_phi"] < nominal["E4_phi"] / 3.0
    assert cal["E2_phi"] < nominal["E2_phi"] * 0.9


@pytest.mark.slow  # a calibration on the 100 s linear drive
@pytest.mark.parametrize("scenario", ["dlc", "fishhook"])
def test_calibrated_roll_model_is_better_on_other_manoeuvres(
    scenario: str,
    logs: dict[str, Path],
    calibrated: CalibrationResult,
    tmp_path: Path,
) -> None:
    """A different drive, the fishhook well beyond the linear range the fit saw."""
    base = _fixed_models(SPRINGS_ONLY)
    nominal = _rms_errors(logs[scenario], base, tmp_path / "nominal", skip=1.0)
    cal = _rms_errors(
        logs[scenario], dataclasses.replace(base, vehicle=calibrated.vehicle), tmp_path / "cal", 1.0
    )
    # observed: dlc 0.49 -> 0.05 deg, fishhook 0.98 -> 0.08 deg
    assert cal["E4_phi"] < nominal["E4_phi"] / 4.0


@pytest.mark.slow  # a calibration on the 100 s linear drive
def test_calibrated_cornering_stiffness_does_not_worsen_e1_yaw_rate(
    errors: dict[str, dict[str, float]],
) -> None:
    assert errors["calibrated"]["E1_r"] <= errors["nominal"]["E1_r"]


@pytest.fixture(scope="session")
def straight(
    plant_run: Callable[[str], ScenarioRun], tmp_path_factory: pytest.TempPathFactory
) -> dict[str, Path]:
    """The straight run's log, with and without the roll-rate gyro: what is refused."""
    out = tmp_path_factory.mktemp("straight")
    run = plant_run("straight")
    return {
        "gyro": write_scenario(run, out / "gyro", 1).log,
        "no_roll_rate": write_scenario(run, out / "no-gyro", 1, sensors=NO_GYRO).log,
    }


NO_GYRO = SensorModel(roll_rate=False)


def test_straight_driving_is_refused(straight: dict[str, Path]) -> None:
    with pytest.raises(CalibrationRefused, match="too little lateral excitation") as info:
        calibrate(straight["gyro"])
    assert info.value.reason == "low-excitation"


def test_a_log_without_roll_rate_is_refused(straight: dict[str, Path]) -> None:
    """Refused for the missing roll rate before anything else is judged."""
    with pytest.raises(CalibrationRefused, match="roll rate") as info:
        calibrate(straight["no_roll_rate"])
    assert info.value.reason == "no-roll-rate"


def _sine_drive(nonlinear_share: float) -> CalibrationData:
    """60 s of 0.3 Hz lateral sine at 3 m/s^2, three times that over the first share."""
    n, dt = 6000, 0.01
    t = np.arange(n) * dt
    ay = 3.0 * np.sin(2 * np.pi * 0.3 * t)
    ay[: int(nonlinear_share * n)] *= 3.0
    ones = np.ones(n, dtype=bool)
    return CalibrationData(
        t=t,
        dt=dt,
        delta_f=ay / 200.0,
        yaw_rate=ay / 15.0,
        ay_m=ay,
        roll_rate=np.zeros(n),
        vx=np.full(n, 15.0),
        usable={name: ones for name in ("delta_f", "yaw_rate", "ay_m", "roll_rate", "vx")},
    )


def test_mostly_non_linear_driving_is_refused() -> None:
    data = _sine_drive(0.9)
    assert np.mean(np.abs(data.ay_m) > LINEAR_LIMIT) > 0.5
    with pytest.raises(CalibrationRefused, match=r"0\.5 g") as info:
        fit_masks(data)
    assert info.value.reason == "non-linear"


def test_samples_beyond_the_linear_range_are_left_out() -> None:
    data = _sine_drive(0.2)
    roll_mask, corner_mask, nonlinear_s = fit_masks(data)
    beyond = np.abs(data.ay_m) > LINEAR_LIMIT
    assert nonlinear_s == pytest.approx(beyond.sum() * data.dt)
    assert not (roll_mask & beyond).any() and not (corner_mask & beyond).any()
    # the guard interval: nothing within GUARD s of a left-out sample
    last_beyond = data.t[beyond].max()
    assert data.t[roll_mask].min() >= last_beyond + GUARD - 1e-9
    assert roll_mask[data.t > last_beyond + GUARD + EDGE].sum() > 0.5 * data.n


@pytest.fixture
def springs_only_config(tmp_path: Path) -> Path:
    """A gateway config whose vehicle is SPRINGS_ONLY (the `calibrated` fixture's base)."""
    base = tmp_path / "springs-only.toml"
    base.write_text(vehicle_to_toml(SPRINGS_ONLY))
    config = tmp_path / "gateway.toml"
    config.write_text(f'vehicle = "{base}"\n')
    return config


@pytest.mark.slow  # a calibration on the 100 s linear drive
def test_cli_writes_a_vehicle_that_loads_back(
    logs: dict[str, Path],
    calibrated: CalibrationResult,
    springs_only_config: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    config = springs_only_config
    out = tmp_path / "vehicle.toml"
    assert main(["calibrate", str(logs["linear1"]), "--config", str(config), "-o", str(out)]) == 0
    assert calibrated.report() in capsys.readouterr().out
    loaded = load_vehicle(out)
    assert loaded == calibrated.vehicle
    assert loaded.roll == calibrated.coefficients
    assert (loaded.C_f, loaded.C_r) == (calibrated.cornering.C_f, calibrated.cornering.C_r)
    assert loaded.roll != SPRINGS_ONLY.roll_coefficients()


def test_cli_refusal_exits_2_with_the_reason_on_stderr(
    straight: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "vehicle.toml"
    assert main(["calibrate", str(straight["gyro"]), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert "calibration refused" in err and "excitation" in err
    assert not out.exists()


def test_a_single_frequency_drive_sets_the_gain_and_leaves_the_resonance_to_the_prior():
    """A 0.3 Hz sine, far below the roll resonance, shows the roll gain and little else:
    the fit takes the gain from the data and what the sine cannot tell from the prior."""
    dt, n = 0.01, 6000
    truth = roll_coefficients_of(0.010, 2 * math.pi * 2.5, 0.3)
    rng = np.random.default_rng(3)
    ay = 3.0 * np.sin(2 * np.pi * 0.3 * np.arange(n) * dt)
    p = simulate_roll_rate(truth, ay, dt) + rng.normal(0.0, math.radians(0.2), n)
    prior = roll_coefficients_of(0.008, 2 * math.pi * 2.2, 0.4)  # the gain 20 % off
    settled = np.arange(n) * dt > 10.0  # the sine's start would excite the resonance
    fit = fit_roll(ay + rng.normal(0.0, 0.08, n), p, settled, dt, prior, 1.0)
    coefficients = fit.report.coefficients
    assert coefficients["K"].source == "data"
    assert fit.coefficients.roll_gain == pytest.approx(truth.roll_gain, rel=0.03)
    assert "prior" in {coefficients["w_n"].source, coefficients["zeta"].source}
    for name in ("w_n", "zeta"):  # reported as known no better than the prior allows
        assert coefficients[name].rel_std_err <= coefficients[name].prior_rel_std + 1e-9


@pytest.mark.slow  # a calibration on the 100 s linear drive
def test_cli_json_is_the_fit(
    logs: dict[str, Path],
    calibrated: CalibrationResult,
    springs_only_config: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    """`calibrate --json`: the coefficients, fits and derived roll model, as JSON."""
    import json

    from rollcan.estimation.adaptation import roll_parameters

    out = tmp_path / "vehicle.toml"
    config = str(springs_only_config)
    argv = ["calibrate", str(logs["linear1"]), "--config", config, "-o", str(out), "--json"]
    assert main(argv) == 0
    data = json.loads(capsys.readouterr().out)
    c = calibrated.coefficients
    assert data["roll"]["coefficients"] == {"d_r1": c.d_r1, "c_r1": c.c_r1, "c_r2": c.c_r2}
    assert data["cornering"]["C_f"] == calibrated.cornering.C_f
    assert data["roll_model"]["K"] == roll_parameters(c)[0]
    assert data["roll_model"]["k_phi"] == calibrated.k_phi
    assert data["written"] == str(out) and load_vehicle(out) == calibrated.vehicle
