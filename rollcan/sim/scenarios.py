"""The named scenarios and `generate`, which writes a scenario's log, truth and sidecar.

    generate("fishhook", out_dir, seed=0, fmt="log") -> ScenarioFiles(log, truth, sidecar)

`run_scenario` simulates without writing and `write_scenario` writes a run's files, so one
plant run can be measured with several sensor models or seeds (the tests share runs so).
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path

import numpy as np

from rollcan.files import write_atomic
from rollcan.progress import Progress, Stream
from rollcan.sim import manoeuvres as m
from rollcan.sim import traps
from rollcan.sim.canlog import FORMATS, encode_frames, write_log
from rollcan.sim.plant import VEHICLE_NAMES, Load, Plant, PlantConfig
from rollcan.sim.run import DT, LIFT_OFF_FORCE, SETTLE_TIME, simulate
from rollcan.sim.sensors import SensorModel, sample
from rollcan.sim.truth import Truth, truth_from_trajectory, write_truth_csv

ManoeuvreFactory = Callable[[float, float], m.Manoeuvre]
"""(wheelbase m, steering ratio) -> Manoeuvre."""

SCENARIOS: dict[str, tuple[str, ManoeuvreFactory]] = {
    "linear": (
        "paper's linear range: 100 s, v_x 5-25 m/s, |a_y| < 0.5 g",
        lambda wb, _sr: m.linear(wb),
    ),
    "linear-multisine": (
        "calibration drive: 120 s multisine 0.04-1.5 Hz, random phases, v_x 8-30 m/s, "
        "|a_y| up to 0.4 g",
        lambda wb, _sr: m.linear_multisine(wb),
    ),
    "gentle-linear": (
        "the linear drive at half its lateral acceleration (0.25 g): for loaded cars",
        lambda wb, _sr: m.linear(wb, peak_g=0.25, name="gentle-linear"),
    ),
    "gentle-multisine": (
        "the multisine drive at 0.25 g: a calibration drive for loaded cars",
        lambda wb, _sr: m.linear_multisine(wb, peak_g=0.25, name="gentle-multisine"),
    ),
    "fishhook": (
        "NHTSA fishhook at 50 mph, friction x0.65: spin-out, no lift-off",
        lambda wb, sr: m.fishhook(wb, sr),
    ),
    "rollover": (
        "fishhook (3.5 A) on stock friction: lifts wheels on the counter-steer, ends there",
        lambda wb, sr: m.fishhook(
            wb, sr, scale=3.5, friction_scale=1.0, name="rollover", end_at_lift_off=True
        ),
    ),
    "fast-rollover": (
        "NHTSA fishhook (6.5 A) on stock friction from 2 s: lifts wheels about 0.2 s into "
        "the first steer, ends there",
        lambda wb, sr: m.fishhook(
            wb, sr, friction_scale=1.0, name="fast-rollover", end_at_lift_off=True, start=2.0
        ),
    ),
    "dlc": ("ISO 3888-1 double lane change at 60 km/h", lambda wb, _sr: m.double_lane_change(wb)),
    "sine-dwell": (
        "FMVSS 126 sine with dwell at 80 km/h, friction x0.55: spin-out",
        lambda wb, _sr: m.sine_with_dwell(wb, friction_scale=0.55),
    ),
    "j-turn": (
        "NHTSA J-turn at 50 mph, friction x0.65: limit cornering, no lift-off",
        lambda wb, sr: m.j_turn(wb, sr),
    ),
    "straight": (
        "straight ahead at 25 m/s for 20 s (no-warning case)",
        lambda _wb, _sr: m.straight(),
    ),
    "parking": (
        "parking speed: full-lock turns both ways at 2 m/s, a pull-away to 6 m/s, 45 s",
        lambda _wb, _sr: m.parking(),
    ),
    "cross-slope": (
        "tilted road: straight at 22 m/s on 0, +2 and -3 deg cross slopes with lane changes",
        lambda _wb, _sr: m.cross_slope(),
    ),
    "banked-curve": (
        "tilted road: level, 2.5 deg cross slope, a 7 deg banked left curve at 3.5 m/s^2",
        lambda _wb, _sr: m.banked_curve(),
    ),
    "grade": (
        "tilted road: 10 % up and down with acceleration and braking",
        lambda _wb, _sr: m.grade_drive(),
    ),
    "mountain-road": (
        "tilted road: 4 minutes of banked curves, cross slopes and grades up to 8 %",
        lambda _wb, _sr: m.mountain_road(),
    ),
}
"""Scenario name -> (one-line description, manoeuvre factory)."""


@dataclass(frozen=True)
class ScenarioFiles:
    """Paths `generate` wrote, and how long it took (s)."""

    log: Path
    truth: Path
    sidecar: Path
    seconds: float = 0.0


@dataclass
class ScenarioRun:
    """Everything one scenario run produced, in memory."""

    name: str
    manoeuvre: m.Manoeuvre
    plant: Plant
    truth: Truth
    ended: str
    lift_off_t: float | None
    extra: dict[str, object] = field(default_factory=dict)


def manoeuvre_for(name: str, vehicle: int = 3, steering_ratio: float = 16.0) -> m.Manoeuvre:
    """The named scenario's manoeuvre for a CommonRoad vehicle."""
    if name not in SCENARIOS:
        raise KeyError(f"unknown scenario {name!r}; known: {', '.join(SCENARIOS)}")
    p = Plant(PlantConfig(vehicle=vehicle)).p
    return SCENARIOS[name][1](p.a + p.b, steering_ratio)


def run_scenario(
    name: str,
    vehicle: int = 3,
    sensors: SensorModel | None = None,
    load: Load | None = None,
    progress: Stream = None,
    cache: Path | None = None,
) -> ScenarioRun:
    """Simulate a named scenario (no files); `load` puts an extra mass on the body;
    `progress`: where to report the simulated time (rollcan.progress).

    `cache`: a folder where runs are kept for other processes of the same code (a test
    session's studies share them so): a run found there is not simulated again.
    """
    sensors = sensors or SensorModel()
    man = manoeuvre_for(name, vehicle, sensors.steering_ratio)
    plant = Plant(PlantConfig(vehicle=vehicle, load=load, friction_scale=man.friction_scale))
    kept = None if cache is None else cache / _cache_name(name, vehicle, sensors, load)
    if kept is not None and kept.exists():
        return ScenarioRun(name, man, plant, *_read_kept(kept))
    bar = Progress(f"simulate {name}", progress)
    traj = simulate(plant, man, progress=bar)
    bar.done()
    truth = truth_from_trajectory(traj, plant.p.R_w)
    if kept is not None:
        _keep(kept, truth, traj.ended, traj.lift_off_t)
    return ScenarioRun(name, man, plant, truth, traj.ended, traj.lift_off_t)


def _cache_name(name: str, vehicle: int, sensors: SensorModel, load: Load | None) -> str:
    """A kept run's file name: the scenario and a digest of what the plant run depends on."""
    key = repr((name, vehicle, sensors.steering_ratio, load)).encode()
    return f"{name}-{vehicle}-{hashlib.sha256(key).hexdigest()[:16]}.npz"


def _keep(path: Path, truth: Truth, ended: str, lift_off_t: float | None) -> None:
    buffer = io.BytesIO()
    lift = math.nan if lift_off_t is None else lift_off_t
    columns = {f.name: getattr(truth, f.name) for f in fields(Truth)}
    np.savez(buffer, ended=np.array(ended), lift_off_t=np.array(lift), **columns)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(path, buffer.getvalue())


def _read_kept(path: Path) -> tuple[Truth, str, float | None]:
    with np.load(path, allow_pickle=False) as kept:
        truth = Truth(**{f.name: kept[f.name] for f in fields(Truth)})
        lift = float(kept["lift_off_t"])
        return truth, str(kept["ended"]), None if math.isnan(lift) else lift


def generate(
    name: str,
    out_dir: str | Path,
    seed: int = 0,
    fmt: str = "log",
    vehicle: int = 3,
    sensors: SensorModel | None = None,
    load: Load | None = None,
    progress: Stream = None,
) -> ScenarioFiles:
    """Write DIR/NAME.<fmt> (CAN log), DIR/NAME.truth.csv and DIR/NAME.json (`progress`:
    where to report the simulation's, rollcan.progress)."""
    if fmt not in FORMATS:
        raise ValueError(f"format {fmt!r}: must be one of {FORMATS}")
    start = time.perf_counter()
    run = run_scenario(name, vehicle, sensors, load, progress)
    return write_scenario(run, out_dir, seed, fmt, sensors, start)


def write_scenario(
    run: ScenarioRun,
    out_dir: str | Path,
    seed: int = 0,
    fmt: str = "log",
    sensors: SensorModel | None = None,
    started: float | None = None,
) -> ScenarioFiles:
    """Write DIR/NAME.<fmt> (`run` measured by `sensors`, of the steering ratio it was
    simulated with, and noise seed `seed`), DIR/NAME.truth.csv and DIR/NAME.json.

    `started`: the time.perf_counter() at which the run began, for the generation time the
    sidecar records (None: 0).
    """
    if fmt not in FORMATS:
        raise ValueError(f"format {fmt!r}: must be one of {FORMATS}")
    sensors = sensors or SensorModel()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    name = run.name
    files = ScenarioFiles(out / f"{name}.{fmt}", out / f"{name}.truth.csv", out / f"{name}.json")
    write_log(files.log, encode_frames(sample(run.truth, sensors, seed)))
    write_truth_csv(files.truth, run.truth)
    seconds = 0.0 if started is None else time.perf_counter() - started
    write_atomic(files.sidecar, json.dumps(sidecar(run, sensors, seed, fmt, seconds), indent=2))
    return replace(files, seconds=seconds)


def sidecar(
    run: ScenarioRun, sensors: SensorModel, seed: int, fmt: str, seconds: float
) -> dict[str, object]:
    """The JSON sidecar: vehicle, manoeuvre, sensor model, seed, how the run ended."""
    p, cfg, tr = run.plant.p, run.plant.config, run.truth
    params = {k: v for k, v in vars(p).items() if isinstance(v, int | float)}
    return {
        "scenario": run.name,
        "description": SCENARIOS[run.name][0],
        "seed": seed,
        "format": fmt,
        "vehicle": {
            "commonroad_parameter_set": cfg.vehicle,
            "name": VEHICLE_NAMES[cfg.vehicle],
            "library": f"commonroad-vehicle-models {traps.LIBRARY_VERSION}",
            "parameters": params,
            "tire": dict(vars(p.tire)),
        },
        "plant": {
            "load": None if cfg.load is None else asdict(cfg.load),
            "friction_scale": cfg.friction_scale,
            "steering_rate_limit_rad_s": cfg.steering_rate_limit,
            "continuous_camber": cfg.continuous_camber,
            "clamp_fz": cfg.clamp_fz,
            "resistance": asdict(cfg.resistance),
            "settle_time_s": SETTLE_TIME,
            "integrator": f"RK4, {DT * 1e3:g} ms",
        },
        "manoeuvre": run.manoeuvre.summary(),
        "sensors": sensors.summary(),
        "ended": run.ended,
        "ended_at_lift_off": run.ended == "lift-off",
        "lift_off_t_s": run.lift_off_t,
        "lift_off_force_N": LIFT_OFF_FORCE,
        "note_after_lift_off": (
            "the plant clamps tyre-formula normal forces but not the unsprung masses' "
            "vertical springs: after lift-off it is not physical, so runs end "
            f"{run.manoeuvre.lift_off_margin} s after it"
        ),
        "duration_s": round(float(tr.t[-1]), 6),
        "peaks": {
            "abs_ay_mps2": float(np.max(np.abs(tr.ay))),
            "abs_phi_deg": math.degrees(float(np.max(np.abs(tr.phi)))),
            "abs_vy_mps": float(np.max(np.abs(tr.vy))),
            "min_fz_N": float(np.min(tr.fz)),
        },
        "generation_s": round(seconds, 2),
    }
