"""The online adaptation's study: does learning while driving make up for a calibration?

    study = run_adaptation_study(out_dir)    # scripts/reproduce-adaptation, docs/adaptation.md

For each CommonRoad vehicle, with the default configuration (adaptation on):
1. from its data sheet, the 100 s linear drive (sensor seed 2): the roll error over the
   last 50 s, against the calibrated vehicle's on the same drive;
2. warm-up: the linear drive leaves a state file; every other scenario (seed 2) starts
   from it, against the calibrated vehicle's cold figures;
3. load: 400 kg 0.5 m above the roof. A gentle (0.25 g) linear drive, seed 1, warms the
   state from the unloaded car's calibration; then the loaded gentle drive (seed 2) against
   a calibration made on the loaded car (its gentle multisine drive), and the first
   WARNING in the loaded `rollover` against the unloaded calibration's;
4. faults, each for 60 s of a 200 s drive (the linear drive twice): a yaw gyro biased by
   +5 deg/s, a stuck roll-rate sensor, an accelerometer ten times noisier than its
   figure. The adaptation must freeze and say so, keep every coefficient in its band,
   and after the fault the roll error must come back to the undisturbed run's.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from rollcan.estimation.adaptation import BANDS, roll_parameters
from rollcan.estimation.bank import EstimatorBank
from rollcan.files import write_atomic
from rollcan.gateway.config import GatewayConfig, default_config
from rollcan.gateway.step import Gateway
from rollcan.offline.evaluate import WarningFigures, evaluate, read_columns
from rollcan.offline.replay import replay, steps
from rollcan.resources import package_data
from rollcan.studies.accuracy import (
    EVALUATION_SEED,
    VEHICLE_NAMES,
    VEHICLES,
    data_sheet_vehicle,
    simulated,
)
from rollcan.studies.pool import map_parts, portable_log
from rollcan.vehicle import VehicleParams, load_vehicle

WARM_SCENARIOS = (
    "fishhook",
    "rollover",
    "fast-rollover",
    "dlc",
    "sine-dwell",
    "j-turn",
    "straight",
)
LOAD_KG, LOAD_ABOVE_ROOF = 400.0, 0.5
YAW_BIAS, STUCK_ROLL_RATE, NOISY_ACCELEROMETER = (
    "yaw gyro +5 deg/s",
    "roll-rate sensor stuck",
    "accelerometer noise x10",
)
FAULTS = (YAW_BIAS, STUCK_ROLL_RATE, NOISY_ACCELEROMETER)
FAULT_WINDOW = (40.0, 100.0)
"""s of the 200 s fault drive during which the fault is on."""
RECOVERED = (140.0, 200.0)
"""s of the fault drive over which recovery is judged (the undisturbed run's same span)."""


@dataclass
class VehicleAdaptation:
    """One vehicle's figures (roll RMS in deg unless named otherwise)."""

    vehicle: int
    linear_last50: dict[str, float] = field(default_factory=dict)
    """'adapted' (data sheet + adaptation), 'data sheet' (adaptation off), 'calibrated'."""
    warmed: dict[str, tuple[float, float]] = field(default_factory=dict)
    """scenario -> (warmed from the data sheet, calibrated cold)."""
    warmed_warnings: dict[str, WarningFigures] = field(default_factory=dict)
    """scenario -> the warmed run's levels, judged by the true LTR (`evaluate`)."""
    load: dict[str, float | None] = field(default_factory=dict)
    """'adapted', 'loaded calibration', 'unloaded calibration' roll RMS on the loaded gentle
    drive; 'warning adapted', 'warning unloaded calibration': first WARNING (s) in the loaded
    rollover; 'lift': its first wheel lift (s)."""
    faults: dict[str, dict[str, float | bool]] = field(default_factory=dict)
    """fault -> 'frozen share' (of the fault window's steps, from 2 s in, with the
    adaptation frozen on a sensor fault and the output saying so), 'in band', 'recovered',
    'undisturbed' (roll RMS over RECOVERED with the fault and without)."""
    trace: dict[str, np.ndarray] = field(default_factory=dict)
    """The linear drive from the data sheet: t, K, w_n, zeta in use, per second."""
    reference: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    """(K, w_n, zeta) of the 'data sheet' and the 'calibrated' vehicle files."""


def write_sim_log(path: Path, truth, sensors, seed: int, edit=None) -> Path:
    """A CAN log at `path` of `truth` measured by `sensors` (noise seed `seed`), the
    samples changed by `edit` first if given (a sensor fault)."""
    from rollcan.sim.canlog import encode_frames, write_log
    from rollcan.sim.sensors import sample

    path.parent.mkdir(parents=True, exist_ok=True)
    samples = sample(truth, sensors, seed)
    if edit is not None:
        edit(samples)
    write_log(path, encode_frames(samples))
    return path


def _truth_run(name: str, vehicle: int, load=None):
    return simulated(name, vehicle, load).truth


def _roll_rms(estimates: Path, truth_csv: Path, start: float, end: float = math.inf) -> float:
    est, truth = read_columns(estimates), read_columns(truth_csv)
    keep = (est["t"] >= start) & (est["t"] <= min(end, truth["t"][-1]))
    ref = np.interp(est["t"][keep], truth["t"], truth["phi"])
    return math.degrees(float(np.sqrt(np.mean((est["phi"][keep] - ref) ** 2))))


def write_truth(truth, path: Path) -> Path:
    """The truth CSV of a simulated run at `path`."""
    from rollcan.sim.truth import write_truth_csv

    path.parent.mkdir(parents=True, exist_ok=True)
    write_truth_csv(path, truth)
    return path


def _replay(log: Path, out: Path, config: GatewayConfig, state: Path | None = None) -> Path:
    replay(log, out, config, progress=None, state_file=state)
    return out / "estimates.csv"


def _first_warning(estimates: Path) -> float | None:
    est = read_columns(estimates)
    hits = np.flatnonzero(est["warning_level"] >= 2)
    return float(est["t"][hits[0]]) if hits.size else None


def _rms_of(load: dict[str, float | None], key: str) -> float:
    """A roll RMS of the load case (always measured; the warning times may be None)."""
    value = load[key]
    if value is None:
        raise ValueError(f"load case: no {key} figure")
    return value


def _trace(log: Path, config: GatewayConfig) -> dict[str, np.ndarray]:
    bank = EstimatorBank(config.vehicle, config.estimator)
    gateway = Gateway(config, bank)
    rows = []
    for result in steps(log, gateway=gateway):
        if round(result.now * 100) % 100 == 0:
            rows.append((result.now, *roll_parameters(bank.roll_choice.coefficients)))
    t, gain, w_n, zeta = (np.array(c) for c in zip(*rows, strict=True))
    return {"t": t, "K": gain, "w_n": w_n, "zeta": zeta}


def _doubled(truth):
    """A truth twice as long: the drive, then the same drive again (one clock)."""
    from dataclasses import fields

    t = truth.t
    step = t[1] - t[0]
    parts = {}
    for f in fields(truth):
        value = getattr(truth, f.name)
        if f.name == "t":
            parts["t"] = np.concatenate([t, t + t[-1] + step])
        else:
            parts[f.name] = np.concatenate([value, value])
    return type(truth)(**parts)


def _fault_edit(fault: str, seed: int, sensors):
    """A function that puts `fault` into the sensor samples during FAULT_WINDOW."""
    rng = np.random.default_rng(seed + 100)
    lo, hi = FAULT_WINDOW

    def edit(samples) -> None:
        imu = samples["IMU_YAW_ACCEL"]
        on = (imu.t >= lo) & (imu.t < hi)
        if fault == YAW_BIAS:
            imu.signals["YawRate"] = imu.signals["YawRate"] + 5.0 * on
        elif fault == NOISY_ACCELEROMETER:
            # ten times the rms in all: independent noise adds in quadrature
            noise = rng.normal(0.0, math.sqrt(99.0) * sensors.lat_noise, on.sum())
            imu.signals["LatAccel"] = imu.signals["LatAccel"].copy()
            imu.signals["LatAccel"][on] += noise
        else:
            roll = samples["IMU_ROLL"]
            stuck = (roll.t >= lo) & (roll.t < hi)
            held = roll.signals["RollRate"][np.argmax(stuck)]
            roll.signals["RollRate"] = np.where(stuck, held, roll.signals["RollRate"])

    return edit


def run_vehicle(vehicle: int, out: Path, log: Callable[[str], None] = print) -> VehicleAdaptation:
    """Every figure of the adaptation study for one vehicle."""
    from rollcan.sim.plant import Load
    from rollcan.sim.sensors import SensorModel

    name, slug = VEHICLE_NAMES[vehicle], VEHICLES[vehicle]
    folder = out / slug
    result = VehicleAdaptation(vehicle)
    base = default_config()
    sheet = data_sheet_vehicle(vehicle)
    calibrated = load_vehicle(package_data() / "vehicles" / f"{slug}.calibrated.toml")
    result.reference = {
        "data sheet": roll_parameters(sheet.roll_coefficients()),
        "calibrated": roll_parameters(calibrated.roll_coefficients()),
    }
    with_sheet, with_cal = replace(base, vehicle=sheet), replace(base, vehicle=calibrated)
    off = replace(with_sheet, estimator=replace(base.estimator, adapt=False))
    sensors = SensorModel()

    log(f"{name}: linear from the data sheet ...")
    truth = _truth_run("linear", vehicle)
    truth_csv = write_truth(truth, folder / "linear" / "truth.csv")
    lin = write_sim_log(folder / "linear" / "linear.log", truth, sensors, EVALUATION_SEED)
    state = folder / "adapted.toml"
    state.unlink(missing_ok=True)
    runs = {
        "adapted": _replay(lin, folder / "linear" / "adapted", with_sheet, state),
        "data sheet": _replay(lin, folder / "linear" / "data-sheet", off),
        "calibrated": _replay(lin, folder / "linear" / "calibrated", with_cal),
    }
    result.linear_last50 = {k: _roll_rms(v, truth_csv, 50.0) for k, v in runs.items()}
    result.trace = _trace(lin, with_sheet)

    for scenario in WARM_SCENARIOS:
        log(f"{name}: {scenario} from the warmed state ...")
        truth = _truth_run(scenario, vehicle)
        truth_csv = write_truth(truth, folder / scenario / "truth.csv")
        path = write_sim_log(folder / scenario / "s.log", truth, sensors, EVALUATION_SEED)
        warm = folder / scenario / "warm.toml"
        write_atomic(warm, state.read_bytes())  # each scenario from the linear drive's state
        warmed = _replay(path, folder / scenario / "warmed", with_sheet, warm)
        cold = _replay(path, folder / scenario / "calibrated", with_cal)
        judged = evaluate(warmed, truth_csv, skip=1.0, config=base.estimator)
        result.warmed[scenario] = (
            judged.figure("phi").rms,
            evaluate(cold, truth_csv, skip=1.0, config=base.estimator).figure("phi").rms,
        )
        result.warmed_warnings[scenario] = judged.warning

    log(f"{name}: {LOAD_KG:g} kg {LOAD_ABOVE_ROOF:g} m above the roof ...")
    load = Load.on_roof(vehicle, LOAD_KG, LOAD_ABOVE_ROOF)
    result.load = _load_case(vehicle, load, folder / "loaded", calibrated, base, sensors)

    for fault in FAULTS:
        log(f"{name}: {fault} ...")
        result.faults[fault] = _fault_case(vehicle, fault, folder / _slug(fault), with_sheet)
    return result


def _load_case(vehicle, load, folder: Path, calibrated: VehicleParams, base, sensors) -> dict:
    from rollcan.offline.calibrate import calibrate

    with_cal = replace(base, vehicle=calibrated)
    warm_truth = _truth_run("gentle-linear", vehicle, load)
    warm_log = write_sim_log(folder / "warm.log", warm_truth, sensors, 1)
    state = folder / "adapted.toml"
    state.unlink(missing_ok=True)
    _replay(warm_log, folder / "warm", with_cal, state)
    cal_truth = _truth_run("gentle-multisine", vehicle, load)
    cal_log = write_sim_log(folder / "calibration.log", cal_truth, sensors, 1)
    loaded_cal = calibrate(cal_log, base, base_vehicle=calibrated).vehicle
    eval_csv = write_truth(warm_truth, folder / "eval" / "truth.csv")
    eval_log = write_sim_log(folder / "eval" / "eval.log", warm_truth, sensors, EVALUATION_SEED)
    out: dict[str, float | None] = {}
    warm_copy = folder / "eval-state.toml"
    write_atomic(warm_copy, state.read_bytes())
    for label, config, st in (
        ("adapted", with_cal, warm_copy),
        ("loaded calibration", replace(base, vehicle=loaded_cal), None),
        (
            "unloaded calibration",
            replace(with_cal, estimator=replace(base.estimator, adapt=False)),
            None,
        ),
    ):
        estimates = _replay(eval_log, folder / "eval" / _slug(label), config, st)
        out[label] = _roll_rms(estimates, eval_csv, 50.0)
    rollover = _truth_run("rollover", vehicle, load)
    rollover_csv = write_truth(rollover, folder / "rollover" / "truth.csv")
    rollover_log = write_sim_log(folder / "rollover" / "r.log", rollover, sensors, EVALUATION_SEED)
    write_atomic(warm_copy, state.read_bytes())
    adapted = _replay(rollover_log, folder / "rollover" / "adapted", with_cal, warm_copy)
    unloaded = replace(with_cal, estimator=replace(base.estimator, adapt=False))
    plain = _replay(rollover_log, folder / "rollover" / "unloaded", unloaded)
    out["warning adapted"] = _first_warning(adapted)
    out["warning unloaded calibration"] = _first_warning(plain)
    truth = read_columns(rollover_csv)
    lifted = np.flatnonzero(truth["wheel_lift"] > 0)
    out["lift"] = float(truth["t"][lifted[0]]) if lifted.size else None
    return out


def _fault_case(vehicle: int, fault: str, folder: Path, config: GatewayConfig) -> dict:
    from rollcan.sim.sensors import SensorModel

    truth = _doubled(_truth_run("linear", vehicle))
    truth_csv = write_truth(truth, folder / "truth.csv")
    sensors = SensorModel()
    clean = write_sim_log(folder / "clean.log", truth, sensors, EVALUATION_SEED)
    faulty = write_sim_log(
        folder / "faulty.log",
        truth,
        sensors,
        EVALUATION_SEED,
        _fault_edit(fault, vehicle, sensors),
    )
    undisturbed = _replay(clean, folder / "clean", config)
    bank = EstimatorBank(config.vehicle, config.estimator)
    gateway = Gateway(config, bank)
    lo, hi = FAULT_WINDOW
    flagged = steps_in_window = 0
    in_band = True
    start = roll_parameters(config.vehicle.roll_coefficients())
    for result in steps(faulty, gateway=gateway):
        used = roll_parameters(bank.roll_choice.coefficients)
        for value, base, (low, high) in zip(used, start, BANDS.values(), strict=True):
            in_band &= low - 1e-9 <= value / base <= high + 1e-9
        # the detectors need a moment: judged from 2 s into the window
        if lo + 2.0 <= result.now < hi:
            steps_in_window += 1
            flagged += result.states.adaptation_fault
    replay(faulty, folder / "faulty", config, progress=None)
    after = _roll_rms(folder / "faulty" / "estimates.csv", truth_csv, *RECOVERED)
    before = _roll_rms(undisturbed, truth_csv, *RECOVERED)
    return {
        "frozen share": flagged / max(steps_in_window, 1),
        "in band": in_band,
        "recovered": after,
        "undisturbed": before,
    }


def _slug(text: str) -> str:
    return "".join(c if c.isalnum() else "-" for c in text).strip("-")


def run_adaptation_study(
    out_dir: str | Path,
    vehicles: tuple[int, ...] = tuple(VEHICLES),
    log: Callable[[str], None] = print,
    workers: int | None = None,
) -> list[VehicleAdaptation]:
    """The study for each vehicle, into `out_dir`; the vehicles on up to `workers`
    processes (default: `study_workers`)."""
    part = functools.partial(run_vehicle, out=Path(out_dir), log=portable_log(log))
    return map_parts(part, vehicles, workers)


def plot_convergence(results: list[VehicleAdaptation], out_png: Path) -> Path:
    """The roll model in use over the linear drive from each car's data sheet, against the
    data sheet's and the calibration's values."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from rollcan.offline.plots import save_figure

    fig, axes = plt.subplots(3, len(results), figsize=(4.2 * len(results), 8), squeeze=False)
    scales = (
        ("K", "roll gain K (deg/g)", math.degrees(9.81)),
        ("w_n", "w_n (Hz)", 0.5 / math.pi),
        ("zeta", "damping ratio", 1.0),
    )
    for col, r in enumerate(results):
        for row, (key, label, scale) in enumerate(scales):
            ax = axes[row][col]
            ax.plot(r.trace["t"], r.trace[key] * scale, "C0-", label="in use (adapted)")
            for name, style in (("data sheet", "C1--"), ("calibrated", "C2:")):
                ax.axhline(
                    r.reference[name][row] * scale, color=style[:2], ls=style[2:], label=name
                )
            ax.set_ylabel(label)
            ax.grid(True, alpha=0.3)
            if row == 0:
                ax.set_title(VEHICLE_NAMES[r.vehicle])
                ax.legend(fontsize=8)
        axes[-1][col].set_xlabel("t (s), linear drive")
    return save_figure(fig, out_png)


LINEAR_FACTOR = 1.3
WARM_FACTOR = 1.2
LOAD_FACTOR = 1.3
RECOVERY_FACTOR = 1.2
FROZEN_SHARE = 0.8
"""Share of a fault's window (from 2 s in) the adaptation must spend frozen and flagged."""


def _warmed_level_targets(out: list, r: VehicleAdaptation) -> None:
    """The warmed state's levels, judged as the accuracy study judges the data sheet's and
    the calibration's: none without cause, and the lifting scenarios' lead."""
    from rollcan.studies.accuracy_checks import LIFTING_SCENARIOS, Target, lift_targets

    def add(name: str, value: float, limit: float, figure: str, at_least: bool = False) -> None:
        out.append(Target(r.vehicle, name, value, limit, figure, at_least))

    warnings = r.warmed_warnings
    false = {s: w.false_warnings for s, w in warnings.items()}
    entered = sum(sum(w.entries_by_level.values()) for w in warnings.values())
    listed = ", ".join(f"{s} {n}" for s, n in false.items() if n) or "none"
    add(
        "warmed by the linear drive: no level without cause (by the true LTR) in any scenario",
        sum(false.values()),
        0,
        f"{listed} (of {entered} entered)",
    )
    for scenario in LIFTING_SCENARIOS:
        w = warnings.get(scenario)
        if w is not None and w.first_lift_t is not None:
            lift_targets(add, f"{scenario}, warmed by the linear drive", w)


def adaptation_targets(results: list[VehicleAdaptation]):  # -> list[accuracy_checks.Target]
    """Every target of the adaptation study, per vehicle."""
    from rollcan.studies.accuracy_checks import Target

    out = []
    for r in results:
        v = r.vehicle
        lin = r.linear_last50
        out.append(
            Target(
                v,
                f"linear, last 50 s, data sheet + adaptation <= {LINEAR_FACTOR}x calibrated",
                lin["adapted"] / lin["calibrated"],
                LINEAR_FACTOR,
                f"{lin['adapted']:.3f} vs {lin['calibrated']:.3f} deg",
            )
        )
        for scenario, (warm, cold) in r.warmed.items():
            out.append(
                Target(
                    v,
                    f"{scenario}, warmed by the linear drive <= {WARM_FACTOR}x calibrated",
                    warm / cold,
                    WARM_FACTOR,
                    f"{warm:.3f} vs {cold:.3f} deg ({warm / cold:.2f}x)",
                )
            )
        _warmed_level_targets(out, r)
        load = r.load
        adapted_rms, loaded_rms, unloaded_rms = (
            _rms_of(load, k) for k in ("adapted", "loaded calibration", "unloaded calibration")
        )
        out.append(
            Target(
                v,
                f"loaded, warmed by a gentle drive <= {LOAD_FACTOR}x a loaded calibration",
                adapted_rms / loaded_rms,
                LOAD_FACTOR,
                f"{adapted_rms:.3f} vs {loaded_rms:.3f} deg (unloaded "
                f"calibration: {unloaded_rms:.3f})",
            )
        )
        adapted, unloaded = load["warning adapted"], load["warning unloaded calibration"]
        lead = math.inf if unloaded is None else unloaded
        out.append(
            Target(
                v,
                "loaded rollover: first WARNING no later than with the unloaded calibration",
                -math.inf if adapted is None else lead - adapted,
                0.0,
                f"{_s(adapted)} vs {_s(unloaded)} (lift {_s(load['lift'])})",
                at_least=True,
            )
        )
        for fault, f in r.faults.items():
            out.append(
                Target(
                    v,
                    f"{fault}: frozen and flagged >= {FROZEN_SHARE:.0%} of the fault",
                    f["frozen share"],
                    FROZEN_SHARE,
                    f"{f['frozen share']:.0%}",
                    at_least=True,
                )
            )
            out.append(
                Target(
                    v,
                    f"{fault}: every coefficient in its band",
                    float(not f["in band"]),
                    0.0,
                    "yes" if f["in band"] else "no",
                )
            )
            ratio = f["recovered"] / f["undisturbed"]
            out.append(
                Target(
                    v,
                    f"{fault}: roll after it <= {RECOVERY_FACTOR}x the undisturbed run",
                    ratio,
                    RECOVERY_FACTOR,
                    f"{f['recovered']:.3f} vs {f['undisturbed']:.3f} deg ({ratio:.2f}x)",
                )
            )
    return out


def _s(x: float | None) -> str:
    return "none" if x is None else f"{x:.2f} s"


def adaptation_markdown(results: list[VehicleAdaptation], figure: str) -> str:
    """The results part of docs/adaptation.md."""
    checked = adaptation_targets(results)
    parts = [
        f"Targets: {sum(t.met for t in checked)} of {len(checked)} met (roll RMS errors, "
        "deg, primary output, default configuration).",
        "",
        "| vehicle | target | met | figure |",
        "|---|---|---|---|",
    ]
    parts += [
        f"| {VEHICLE_NAMES[t.vehicle]} | {t.name} | {'yes' if t.met else '**no**'} | {t.figure} |"
        for t in checked
    ]
    parts += ["", f"![convergence]({figure})", ""]
    parts += ["The roll model in use at the end of the linear drive (from the data sheet):", ""]
    parts += ["| vehicle | | K (deg/g) | w_n (Hz) | zeta |", "|---|---|---:|---:|---:|"]
    deg_g, hz = math.degrees(9.81), 0.5 / math.pi
    for r in results:
        rows = (
            ("adapted", (r.trace["K"][-1], r.trace["w_n"][-1], r.trace["zeta"][-1])),
            ("data sheet", r.reference["data sheet"]),
            ("calibrated", r.reference["calibrated"]),
        )
        for label, (gain, w_n, zeta) in rows:
            parts.append(
                f"| {VEHICLE_NAMES[r.vehicle]} | {label} | {gain * deg_g:.3f} | "
                f"{w_n * hz:.3f} | {zeta:.3f} |"
            )
    return "\n".join(parts) + "\n"


RESULTS_START = "<!-- results:start (written by scripts/reproduce-adaptation) -->"
RESULTS_END = "<!-- results:end -->"


def write_docs(results: list[VehicleAdaptation], docs_dir: Path) -> list[Path]:
    """docs_dir/figures/adaptation.png and the results part of docs_dir/adaptation.md
    (between its markers)."""
    png = plot_convergence(results, docs_dir / "figures" / "adaptation.png")
    page = docs_dir / "adaptation.md"
    text = page.read_text()
    start, end = text.find(RESULTS_START), text.find(RESULTS_END)
    if start < 0 or end < start:
        raise ValueError(f"{page}: no results markers")
    body = adaptation_markdown(results, "figures/adaptation.png")
    write_atomic(page, text[: start + len(RESULTS_START)] + "\n" + body + text[end:])
    return [png, page]
