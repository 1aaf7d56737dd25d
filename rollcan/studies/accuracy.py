"""The accuracy study: three vehicles, two vehicle files, three sensor sets, every scenario.

    study = run_study(out_dir)          # scripts/reproduce-paper; tests/studies/test_accuracy.py

For each CommonRoad vehicle (1 Ford Escort, 2 BMW 320i, 3 VW Vanagon), as a user of that
car would:
1. the data-sheet vehicle file (rollcan/data/vehicles/<slug>.toml, from its spec sheet);
2. a calibrated one: `rollcan calibrate` on a 120 s linear-multisine drive (sensor seed
   1), the data sheet as the prior; the evaluation never sees the plant's internals;
3. every scenario simulated once and measured three ways (sensor seed 2): with the
   roll-rate gyro, without it, and as a production chassis bus (coarse steps, 50 Hz wheel
   speeds, no gyro);
4. each log replayed through the gateway's step with the default configuration and each
   vehicle file, and every estimator compared with the truth (`rollcan evaluate`).
"""

from __future__ import annotations

import functools
import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from rollcan.files import write_atomic
from rollcan.gateway.config import GatewayConfig, default_config
from rollcan.offline.evaluate import Evaluation, LtrFigures, evaluate
from rollcan.offline.replay import replay
from rollcan.resources import package_data
from rollcan.vehicle import VehicleParams, load_vehicle, vehicle_to_toml

if TYPE_CHECKING:
    from rollcan.sim.sensors import SensorModel

VEHICLES = {1: "ford-escort", 2: "bmw-320i", 3: "vw-vanagon"}
"""CommonRoad parameter set -> the stem of its shipped vehicle files."""
VEHICLE_NAMES = {1: "Ford Escort", 2: "BMW 320i", 3: "VW Vanagon"}
SCENARIOS = (
    "linear", "fishhook", "rollover", "fast-rollover", "dlc", "sine-dwell", "j-turn", "straight"
)  # fmt: skip
LIMIT_SCENARIOS = ("fishhook", "dlc", "sine-dwell", "j-turn")
"""The limit manoeuvres of the targets (rollover ends at lift-off and is judged by its
warning)."""
SENSOR_SETS = ("gyro", "no gyro", "production")
VEHICLE_FILES = ("calibrated", "data sheet")
CALIBRATION_SCENARIO = "linear-multisine"
CALIBRATION_SEED = 1
EVALUATION_SEED = 2
SKIP = 1.0
"""s at the start of each log left out of the errors (the filters start from zero)."""
SPIN_OUT_SIDESLIP = math.radians(10.0)
"""A run whose true sideslip |v_y / v_x| passes this is a spin-out (looser v_y target)."""


@dataclass(frozen=True)
class Row:
    """One replay: which car, vehicle file, sensor set and scenario, and its evaluation."""

    vehicle: int
    vehicle_file: str
    sensors: str
    scenario: str
    evaluation: Evaluation
    lifted: bool
    """The plant lifted a wheel (the truth's wheel_lift)."""
    spin_out: bool
    estimates: Path

    def rms(self, column: str) -> float:
        """RMS error of an estimates.csv column, display units (deg, deg/s, m/s)."""
        return self.evaluation.figure(column).rms

    @property
    def ltr(self) -> LtrFigures:
        """The LTR against the tyres' (every study replay writes the ltr column)."""
        if self.evaluation.ltr is None:
            raise ValueError(f"{self.key}: the estimates have no ltr column")
        return self.evaluation.ltr

    @property
    def key(self) -> tuple[int, str, str, str]:
        return (self.vehicle, self.vehicle_file, self.sensors, self.scenario)


@dataclass
class Study:
    """Every row, the calibrations' reports, the vehicle files and the time each part took."""

    rows: list[Row]
    calibration_reports: dict[int, str]
    vehicles: dict[tuple[int, str], VehicleParams]
    seconds: dict[str, float] = field(default_factory=dict)

    def row(self, vehicle: int, vehicle_file: str, sensors: str, scenario: str) -> Row:
        return self._by_key[(vehicle, vehicle_file, sensors, scenario)]

    def __post_init__(self) -> None:
        self._by_key = {r.key: r for r in self.rows}


def sensor_model(sensors: str) -> SensorModel:
    """The simulator's sensor model for a sensor-set name (needs the `sim` extra)."""
    from rollcan.sim.sensors import PRODUCTION, SensorModel

    return {
        "gyro": SensorModel(),
        "no gyro": SensorModel(roll_rate=False),
        "production": PRODUCTION,
    }[sensors]


def data_sheet_vehicle(vehicle: int) -> VehicleParams:
    """The shipped data-sheet vehicle file of a CommonRoad vehicle."""
    return load_vehicle(package_data() / "vehicles" / f"{VEHICLES[vehicle]}.toml")


SIM_CACHE: Path | None = None
"""A folder where `simulated` keeps its runs for the other processes of the same code (a
test session sets one: its studies' workers then share the simulator's runs); None: each
process simulates its own."""


@functools.lru_cache(maxsize=32)
def simulated(name: str, vehicle: int, load=None):  # -> rollcan.sim.scenarios.ScenarioRun
    """A scenario's run on the plant, simulated once per process, or once per `SIM_CACHE`
    (the studies share them; the plant is deterministic, and nothing writes into a run)."""
    from rollcan.sim.scenarios import run_scenario

    return run_scenario(name, vehicle, load=load, cache=SIM_CACHE)


def _simulate(name: str, vehicle: int, out: Path, seeds_and_sensors: dict[str, tuple]) -> Path:
    """Simulate once; write the truth CSV, the sidecar and one log per sensor set."""
    from rollcan.sim.canlog import encode_frames, write_log
    from rollcan.sim.scenarios import sidecar
    from rollcan.sim.sensors import sample
    from rollcan.sim.truth import write_truth_csv

    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    run = simulated(name, vehicle)
    truth = out / "truth.csv"
    write_truth_csv(truth, run.truth)
    for tag, (seed, sensors) in seeds_and_sensors.items():
        write_log(out / f"{tag}.log", encode_frames(sample(run.truth, sensors, seed)))
    meta = sidecar(run, sensor_model("gyro"), EVALUATION_SEED, "log", time.perf_counter() - start)
    write_atomic(out / "scenario.json", json.dumps(meta, indent=2))
    return truth


def calibrated_vehicle(vehicle: int, out: Path, config: GatewayConfig) -> tuple[VehicleParams, str]:
    """`rollcan calibrate` on the vehicle's multisine drive, its data sheet the prior."""
    from rollcan.offline.calibrate import calibrate

    _simulate(
        CALIBRATION_SCENARIO, vehicle, out, {"gyro": (CALIBRATION_SEED, sensor_model("gyro"))}
    )
    result = calibrate(out / "gyro.log", config, base_vehicle=data_sheet_vehicle(vehicle))
    return result.vehicle, result.report()


def _sideslip_peak(truth_csv: Path) -> float:
    from rollcan.offline.evaluate import read_columns

    truth = read_columns(truth_csv)
    return float(np.max(np.abs(np.arctan2(truth["vy"], np.maximum(truth["vx"], 0.1)))))


def run_study(
    out_dir: str | Path,
    vehicles: tuple[int, ...] = tuple(VEHICLES),
    scenarios: tuple[str, ...] = SCENARIOS,
    log: Callable[[str], None] = print,
    workers: int | None = None,
) -> Study:
    """Run the study into `out_dir` (logs, truths, replays); returns every figure. The
    vehicles on up to `workers` processes (default: `study_workers`)."""
    from rollcan.studies.pool import map_parts, portable_log

    part = functools.partial(
        _vehicle_study, out=Path(out_dir), scenarios=scenarios, log=portable_log(log)
    )
    parts = map_parts(part, vehicles, workers)
    return Study(
        [row for one in parts for row in one.rows],
        {v: text for one in parts for v, text in one.calibration_reports.items()},
        {key: params for one in parts for key, params in one.vehicles.items()},
        {name: s for one in parts for name, s in one.seconds.items()},
    )


def _vehicle_study(
    vehicle: int, out: Path, scenarios: tuple[str, ...], log: Callable[[str], None]
) -> Study:
    """One vehicle's part of the study: its calibration and every scenario's replays."""
    base = default_config()
    rows: list[Row] = []
    files: dict[tuple[int, str], VehicleParams] = {}
    name = VEHICLE_NAMES[vehicle]
    start = time.perf_counter()
    log(f"{name}: calibrating on {CALIBRATION_SCENARIO} (sensor seed {CALIBRATION_SEED}) ...")
    calibrated, report = calibrated_vehicle(vehicle, out / VEHICLES[vehicle] / "calibration", base)
    files[(vehicle, "calibrated")] = calibrated
    files[(vehicle, "data sheet")] = data_sheet_vehicle(vehicle)
    for scenario in scenarios:
        log(f"{name}: {scenario} ...")
        folder = out / VEHICLES[vehicle] / scenario
        logs = {s: (EVALUATION_SEED, sensor_model(s)) for s in SENSOR_SETS}
        truth = _simulate(scenario, vehicle, folder, {_tag(s): v for s, v in logs.items()})
        spin_out = _sideslip_peak(truth) > SPIN_OUT_SIDESLIP
        for vehicle_file in VEHICLE_FILES:
            config = replace(base, vehicle=files[(vehicle, vehicle_file)])
            for sensors in SENSOR_SETS:
                replay_dir = folder / f"replay-{_tag(vehicle_file)}-{_tag(sensors)}"
                replay(folder / f"{_tag(sensors)}.log", replay_dir, config, progress=None)
                estimates = replay_dir / "estimates.csv"
                evaluation = evaluate(estimates, truth, skip=SKIP, config=base.estimator)
                lifted = evaluation.warning.first_lift_t is not None
                row = Row(
                    vehicle, vehicle_file, sensors, scenario, evaluation, lifted, spin_out,
                    estimates,
                )  # fmt: skip
                rows.append(row)
    return Study(rows, {vehicle: report}, files, {name: time.perf_counter() - start})


def write_calibrated_vehicles(study: Study, folder: Path) -> list[Path]:
    """Write each calibrated vehicle as `<slug>.calibrated.toml` into `folder`."""
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    for (vehicle, kind), params in sorted(study.vehicles.items()):
        if kind != "calibrated":
            continue
        path = folder / f"{VEHICLES[vehicle]}.calibrated.toml"
        header = (
            f"# {VEHICLE_NAMES[vehicle]}: rollcan calibrate on the simulator's "
            f"{CALIBRATION_SCENARIO} drive (sensor seed {CALIBRATION_SEED}), written by "
            "scripts/reproduce-paper\n"
        )
        write_atomic(path, header + vehicle_to_toml(params))
        written.append(path)
    return written


def _tag(name: str) -> str:
    return name.replace(" ", "-")
