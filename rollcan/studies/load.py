"""A loaded car and a data sheet that is off, told apart (docs/adaptation.md).

    cases = run_load_study(out_dir)      # scripts/reproduce-load

For each CommonRoad vehicle, the default configuration, the data sheet as vehicle file
and a roll gyro (sensor seed 1 for the warm-up drives, 2 for what is judged):

- **loaded after unloaded**: the 100 s gentle (0.25 g) linear drive of the car unloaded,
  then the same drive loaded (`LOAD_KG` kg `LOAD_ABOVE_ROOF` m above the roof), both
  warming one state file, as `rollcan replay --state` would on two days;
- **loaded from scratch**: the loaded drive alone (no drive of the car unloaded in the
  state: the assumption applies);
- **stiffness -20 % / +20 %**: the unloaded car with a data sheet whose roll stiffness is
  20 % low or high, warmed by its unloaded drive.

From each warmed state file the limit manoeuvres (`MANOEUVRES`, loaded or not as the car
is) are replayed. Measured: the CG raise the rollover index assumes (the load ratio),
the primary roll RMS (loaded cases: against a calibration made on the loaded car, its
gentle multisine drive; from the start: the loaded fishhook rolls the van over within 0.9 s),
and every WARNING and CRITICAL entry judged by the true LTR as every study judges it
(rollcan.offline.evaluate: >= the level's threshold, 0.8 / 0.95, within +/-0.2 s, or a
wheel lifting within 0.5 s), with the first CRITICAL against the first lift.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field, replace
from pathlib import Path

from rollcan.estimation.adaptation import roll_parameters
from rollcan.estimation.bank import EstimatorBank
from rollcan.files import write_atomic
from rollcan.gateway.adapted_state import read_state
from rollcan.gateway.config import GatewayConfig, default_config
from rollcan.offline.evaluate import evaluate
from rollcan.offline.replay import replay
from rollcan.studies.accuracy import EVALUATION_SEED, VEHICLE_NAMES, VEHICLES, data_sheet_vehicle
from rollcan.studies.adaptation import LOAD_ABOVE_ROOF, LOAD_KG, write_sim_log, write_truth
from rollcan.studies.pool import map_parts, portable_log
from rollcan.vehicle import VehicleParams

MANOEUVRES = ("dlc", "fishhook", "rollover")
CASES = ("loaded after unloaded", "loaded from scratch", "stiffness -20 %", "stiffness +20 %")
WARM_SEED = 1


@dataclass
class ManoeuvreFigures:
    """One limit manoeuvre from a warmed state: roll RMS (deg, and the loaded calibration's
    where the car is loaded), the level entries without cause, and the first CRITICAL and
    the first lift (s, None: none)."""

    roll_rms: float
    calibrated_roll_rms: float | None
    unfounded: dict[str, int]
    first_critical: float | None
    first_lift: float | None


@dataclass
class LoadCase:
    vehicle: int
    case: str
    load_ratio: float
    """The CG raise the rollover index assumes: the learnt gain over the unloaded car's."""
    gain_ratio: float
    """The learnt roll gain over the data sheet's."""
    manoeuvres: dict[str, ManoeuvreFigures] = field(default_factory=dict)


def _sim_log(name: str, vehicle: int, load, folder: Path, seed: int) -> tuple[Path, Path]:
    """(log, truth CSV) of a scenario, written under `folder`."""
    from rollcan.sim.sensors import SensorModel
    from rollcan.studies.accuracy import simulated

    truth = simulated(name, vehicle, load).truth
    csv = write_truth(truth, folder / "truth.csv")
    return write_sim_log(folder / f"seed{seed}.log", truth, SensorModel(), seed), csv


def _ratios(state: Path, vehicle: VehicleParams, config: GatewayConfig) -> tuple[float, float]:
    """(load ratio, gain over the data sheet's) of the model a bank restored from `state`
    uses."""
    bank = EstimatorBank(vehicle, config.estimator)
    learnt = read_state(state, vehicle)
    if learnt is not None:
        bank.restore_adaptation(learnt)
    gain = roll_parameters(bank.roll_choice.coefficients)[0]
    return bank.unloaded.load_ratio(gain), gain / vehicle.roll_coefficients().roll_gain


def run_case(vehicle: int, case: str, out: Path, log: Callable[[str], None] = print) -> LoadCase:
    """One case of the study for one vehicle (module docs)."""
    from rollcan.offline.calibrate import calibrate
    from rollcan.sim.plant import Load

    base = default_config()
    sheet = data_sheet_vehicle(vehicle)
    if case.startswith("stiffness"):
        factor = 0.8 if "-" in case else 1.2
        sheet = replace(sheet, k_phi=factor * sheet.k_phi, name=f"{sheet.name}, {case}")
    config = replace(base, vehicle=sheet)
    loaded = case.startswith("loaded")
    load = Load.on_roof(vehicle, LOAD_KG, LOAD_ABOVE_ROOF) if loaded else None
    folder = out / VEHICLES[vehicle] / case.replace(" ", "-").replace("%", "pc")
    state = folder / "adapted.toml"
    state.unlink(missing_ok=True)
    log(f"{VEHICLE_NAMES[vehicle]}, {case}: warm-up ...")
    drives = [None, load] if case == "loaded after unloaded" else [load]
    for i, drive_load in enumerate(drives):
        warm, _ = _sim_log("gentle-linear", vehicle, drive_load, folder / f"warm{i}", WARM_SEED)
        replay(warm, folder / f"warm{i}" / "replay", config, progress=None, state_file=state)
    load_ratio, gain_ratio = _ratios(state, sheet, config)
    result = LoadCase(vehicle, case, load_ratio, gain_ratio)
    loaded_calibration = None
    if loaded:
        cal_log, _ = _sim_log("gentle-multisine", vehicle, load, folder / "calibration", WARM_SEED)
        loaded_calibration = calibrate(cal_log, base, base_vehicle=sheet).vehicle
    for name in MANOEUVRES:
        log(f"{VEHICLE_NAMES[vehicle]}, {case}: {name} ...")
        path, truth_csv = _sim_log(name, vehicle, load, folder / name, EVALUATION_SEED)
        copy = folder / name / "state.toml"
        write_atomic(copy, state.read_bytes())
        estimates = folder / name / "warmed"
        replay(path, estimates, config, progress=None, state_file=copy)
        ev = evaluate(estimates / "estimates.csv", truth_csv, skip=0.0, config=base.estimator)
        calibrated_rms = None
        if loaded_calibration is not None:
            cal_dir = folder / name / "loaded-calibration"
            replay(path, cal_dir, replace(base, vehicle=loaded_calibration), progress=None)
            cal = evaluate(cal_dir / "estimates.csv", truth_csv, skip=0.0, config=base.estimator)
            calibrated_rms = cal.figure("phi").rms
        result.manoeuvres[name] = ManoeuvreFigures(
            roll_rms=ev.figure("phi").rms,
            calibrated_roll_rms=calibrated_rms,
            unfounded={k: ev.warning.false_by_level[k] for k in ("WARNING", "CRITICAL")},
            first_critical=ev.warning.first_level_t["CRITICAL"],
            first_lift=ev.warning.first_lift_t,
        )
    return result


def run_load_study(
    out_dir: str | Path,
    vehicles: Iterable[int] = tuple(VEHICLES),
    cases: Iterable[str] = CASES,
    log: Callable[[str], None] = print,
    workers: int | None = None,
) -> list[LoadCase]:
    """Every case on every vehicle, into `out_dir`; the vehicles on up to `workers`
    processes (default: `study_workers`)."""
    part = functools.partial(
        _vehicle_cases, cases=tuple(cases), out=Path(out_dir), log=portable_log(log)
    )
    return [c for cases_of in map_parts(part, vehicles, workers) for c in cases_of]


def _vehicle_cases(
    vehicle: int, cases: tuple[str, ...], out: Path, log: Callable[[str], None]
) -> list[LoadCase]:
    return [run_case(vehicle, c, out, log) for c in cases]


def _s(value: float | None) -> str:
    return "-" if value is None else f"{value:.2f}"


def report(cases: list[LoadCase]) -> str:
    """docs/adaptation.md's load figures: one row per case and manoeuvre."""
    lines = [
        "| vehicle | case | load ratio (CG raise) | gain / data sheet | manoeuvre | roll RMS "
        "(deg) | loaded calibration (deg) | WARNING / CRITICAL without cause | first "
        "CRITICAL / lift (s) |",
        "|---|---|---:|---:|---|---:|---:|---:|---:|",
    ]
    for c in cases:
        for name, m in c.manoeuvres.items():
            cal = "-" if m.calibrated_roll_rms is None else f"{m.calibrated_roll_rms:.3f}"
            lines.append(
                f"| {VEHICLE_NAMES[c.vehicle]} | {c.case} | {c.load_ratio:.2f} | "
                f"{c.gain_ratio:.2f} | {name} | {m.roll_rms:.3f} | {cal} | "
                f"{m.unfounded['WARNING']} / {m.unfounded['CRITICAL']} | "
                f"{_s(m.first_critical)} / {_s(m.first_lift)} |"
            )
    return "\n".join(lines) + "\n"
