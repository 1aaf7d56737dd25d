"""Reproduce the paper on the reference simulator, then compare rollcan's own estimators.

    reproduce(out_dir, docs_dir)   # scripts/reproduce-paper

1. Simulates every scenario once (the plant is the slow part) and writes its CAN log twice,
   with and without the roll-rate gyro, with the default sensor model (seed 2).
2. Calibrates the vehicle (`rollcan calibrate`) on a separate linear-range log (seed 1),
   as a user with a test car would: the evaluation never sees the plant's internals.
3. Replays every log through the gateway's step with the calibrated vehicle and compares
   every estimator with the truth; checks the paper's six findings and rollcan's targets
   on the computed figures; writes docs/results.md, the figures and the calibrated vehicle.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, replace
from pathlib import Path

from rollcan.gateway.config import GatewayConfig, default_config
from rollcan.offline.evaluate import Evaluation, evaluate, format_table
from rollcan.offline.replay import replay
from rollcan.vehicle import VehicleParams, vehicle_to_toml

SCENARIO_ORDER = ("linear", "fishhook", "rollover", "dlc", "sine-dwell", "j-turn", "straight")
CALIBRATION_SEED = 1
EVALUATION_SEED = 2
SKIP = 1.0  # s at the start of each log left out of the errors (filters start from zero)

PAPER_ROLL = ("E1_phi", "E2_phi", "E3_phi", "E4_phi")
PAPER_ROLL_NO_GYRO = ("E3_phi", "E4_phi")
PAPER_VY = ("E1_vy", "E3_vy", "vy_old", "vy_new")


@dataclass(frozen=True)
class ScenarioLogs:
    name: str
    with_gyro: Path
    without_gyro: Path
    truth: Path
    sidecar: dict


def write_scenario(name: str, out: Path, seed: int) -> ScenarioLogs:
    """Simulate `name` once; write its truth and its log with and without the roll gyro."""
    from rollcan.sim.canlog import encode_frames, write_log
    from rollcan.sim.scenarios import run_scenario, sidecar
    from rollcan.sim.sensors import SensorModel, sample
    from rollcan.sim.truth import write_truth_csv

    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    run = run_scenario(name)
    truth = out / f"{name}.truth.csv"
    write_truth_csv(truth, run.truth)
    paths = {}
    for gyro in (True, False):
        sensors = SensorModel(roll_rate=gyro)
        path = out / f"{name}{'' if gyro else '-no-roll-rate'}.log"
        write_log(path, encode_frames(sample(run.truth, sensors, seed)))
        paths[gyro] = path
    meta = sidecar(run, SensorModel(), seed, "log", time.perf_counter() - start)
    (out / f"{name}.json").write_text(json.dumps(meta, indent=2))
    return ScenarioLogs(name, paths[True], paths[False], truth, meta)


def calibrated_vehicle(linear_log: Path, config: GatewayConfig) -> tuple[VehicleParams, str]:
    """The vehicle `rollcan calibrate` identifies from a linear-range log, and its report."""
    from rollcan.offline.calibrate import calibrate

    result = calibrate(linear_log, config)
    return result.vehicle, result.report()


@dataclass
class Row:
    """One scenario and sensor set: its evaluation and the figures the tables need."""

    scenario: str
    gyro: bool
    evaluation: Evaluation
    lifted: bool

    def rms(self, column: str) -> float:
        return self.evaluation.figure(column).rms

    def best(self, columns: tuple[str, ...]) -> tuple[str, float]:
        figures = [(c, self.rms(c)) for c in columns]
        return min(figures, key=lambda f: f[1])


def reproduce(out_dir: str | Path, docs_dir: str | Path, log=print) -> dict[str, object]:
    """Run the whole study; writes docs_dir/results.md; returns the figures."""
    out, docs = Path(out_dir), Path(docs_dir)
    figures_dir = docs / "figures"
    figures_dir.mkdir(parents=True, exist_ok=True)
    base = default_config()
    rollcan_estimator = replace(base.estimator, primary="rollcan")

    log("simulating the calibration log (linear, seed 1) ...")
    calib = write_scenario("linear", out / "calibration", CALIBRATION_SEED)
    vehicle, calibration_report = calibrated_vehicle(calib.with_gyro, base)
    (docs / "calibrated-vehicle.toml").write_text(vehicle_to_toml(vehicle))
    config = replace(base, vehicle=vehicle, estimator=rollcan_estimator)

    rows: list[Row] = []
    timings = {}
    for name in SCENARIO_ORDER:
        log(f"simulating {name} ...")
        t0 = time.perf_counter()
        logs = write_scenario(name, out / name, EVALUATION_SEED)
        timings[name] = time.perf_counter() - t0
        for gyro, path in ((True, logs.with_gyro), (False, logs.without_gyro)):
            replay_dir = out / name / ("replay" if gyro else "replay-no-roll-rate")
            replay(path, replay_dir, config, progress=None)
            evaluation = evaluate(replay_dir / "estimates.csv", logs.truth, skip=SKIP)
            lifted = evaluation.warning.first_lift_t is not None
            rows.append(Row(name, gyro, evaluation, lifted))
            if gyro:
                from rollcan.offline.plots import plot_run

                plot_run(
                    replay_dir / "estimates.csv",
                    logs.truth,
                    figures_dir / f"{name}.png",
                    f"{name} (calibrated vehicle, roll-rate gyro fitted)",
                )
    text = results_markdown(rows, calibration_report, vehicle, timings)
    (docs / "results.md").write_text(text)
    return {"rows": rows, "vehicle": vehicle, "headline": headline_table(rows)}


HEADLINE_START = "<!-- headline:start (written by scripts/reproduce-paper) -->"
HEADLINE_END = "<!-- headline:end -->"


def update_readme(readme: Path, headline: str) -> bool:
    """Replace the headline table between the README's markers; False if it has none."""
    text = readme.read_text()
    start, end = text.find(HEADLINE_START), text.find(HEADLINE_END)
    if start < 0 or end < start:
        return False
    readme.write_text(text[: start + len(HEADLINE_START)] + "\n" + headline + "\n" + text[end:])
    return True


def _fmt(x: float | None, unit: str = "") -> str:
    return "-" if x is None else f"{x:.3f}{unit}"


def headline_table(rows: list[Row]) -> str:
    """Per scenario and sensor set: the paper's best against rollcan's E5/E6."""
    lines = [
        "| scenario | roll-rate gyro | roll RMS, paper's best (deg) | roll RMS, E5 (deg) "
        "| roll rate RMS, paper's best (deg/s) | roll rate RMS, E5 (deg/s) "
        "| v_y RMS, paper's best (m/s) | v_y RMS, E6 (m/s) |",
        "|---|---|---|---:|---|---:|---|---:|",
    ]
    for r in rows:
        roll_cols = PAPER_ROLL if r.gyro else PAPER_ROLL_NO_GYRO
        roll_name, roll = r.best(roll_cols)
        rate_name, rate = r.best(tuple(c.replace("_phi", "_p") for c in roll_cols))
        vy_name, vy = r.best(PAPER_VY)
        lines.append(
            f"| {r.scenario} | {'yes' if r.gyro else 'no'} | {roll:.3f} ({roll_name}) "
            f"| {r.rms('E5_phi'):.3f} | {rate:.3f} ({rate_name}) | {r.rms('E5_p'):.3f} "
            f"| {vy:.3f} ({vy_name}) | {r.rms('E6_vy'):.3f} |"
        )
    return "\n".join(lines)


def warning_table(rows: list[Row]) -> str:
    lines = [
        "| scenario | gyro | first CAUTION | first WARNING | first CRITICAL | first wheel lift "
        "| WARNING lead | highest level |",
        "|---|---|---:|---:|---:|---:|---:|---|",
    ]
    for r in rows:
        w = r.evaluation.warning
        first = w.first_level_t
        lines.append(
            f"| {r.scenario} | {'yes' if r.gyro else 'no'} | {_fmt(first['CAUTION'], ' s')} "
            f"| {_fmt(first['WARNING'], ' s')} | {_fmt(first['CRITICAL'], ' s')} "
            f"| {_fmt(w.first_lift_t, ' s')} | {_fmt(w.lead_warning, ' s')} | {w.max_level} |"
        )
    return "\n".join(lines)


def findings(rows: list[Row]) -> list[tuple[str, bool, str]]:
    """The paper's six findings, each checked on the computed figures: (claim, holds, why)."""
    by = {(r.scenario, r.gyro): r for r in rows}
    lin, fh, fh_ng = by[("linear", True)], by[("fishhook", True)], by[("fishhook", False)]
    out = []
    r_err = lin.evaluation.figure("E1_r")
    vy_err = lin.evaluation.figure("E1_vy")
    out.append(
        (
            "1. Linear range: E1 estimates v_y and r well (under 5 %); r better than v_y.",
            r_err.rms < 0.05 * r_err.truth_peak
            and r_err.rms / r_err.truth_peak < vy_err.rms / vy_err.truth_peak,
            f"E1 r RMS {r_err.rms:.3f} deg/s = {100 * r_err.rms / r_err.truth_peak:.1f} % of "
            f"peak; v_y RMS {vy_err.rms:.3f} m/s = {100 * vy_err.rms / vy_err.truth_peak:.1f} %",
        )
    )
    lin_ng = by[("linear", False)]
    out.append(
        (
            "2. Linear range: E1 and E2 roll both accurate; without roll rate (E3, E4) almost "
            "as accurate.",
            max(lin.rms("E1_phi"), lin.rms("E2_phi")) < 0.5
            and min(lin_ng.rms("E3_phi"), lin_ng.rms("E4_phi"))
            < 2 * min(lin.rms("E1_phi"), lin.rms("E2_phi")),
            f"roll RMS E1 {lin.rms('E1_phi'):.3f}, E2 {lin.rms('E2_phi'):.3f}, "
            f"E3 {lin_ng.rms('E3_phi'):.3f}, E4 {lin_ng.rms('E4_phi'):.3f} deg",
        )
    )
    out.append(
        (
            "3. Fishhook: E1's v_y deviates badly; E1's roll is worse than E2's.",
            fh.rms("E1_vy") > 0.3 * fh.evaluation.figure("E1_vy").truth_peak
            and fh.rms("E1_phi") > fh.rms("E2_phi"),
            f"E1 v_y RMS {fh.rms('E1_vy'):.2f} m/s (peak "
            f"{fh.evaluation.figure('E1_vy').truth_peak:.1f}); roll RMS E1 "
            f"{fh.rms('E1_phi'):.3f} vs E2 {fh.rms('E2_phi'):.3f} deg",
        )
    )
    out.append(
        (
            "4. Fishhook without roll-rate sensor: E3 has large roll and roll-rate errors; E4 "
            "is better but its roll-rate error is still significant.",
            fh_ng.rms("E3_phi") > fh_ng.rms("E4_phi")
            and fh_ng.rms("E3_p") > fh_ng.rms("E4_p")
            and fh_ng.rms("E4_p") > fh.rms("E2_p"),
            f"roll RMS E3 {fh_ng.rms('E3_phi'):.3f} vs E4 {fh_ng.rms('E4_phi'):.3f} deg; roll "
            f"rate RMS E3 {fh_ng.rms('E3_p'):.3f} vs E4 {fh_ng.rms('E4_p'):.3f} deg/s (E2 with "
            f"the gyro: {fh.rms('E2_p'):.3f})",
        )
    )
    out.append(
        (
            "5. Fishhook v_y: integration beats E1; the new method reduces the integration "
            "error significantly (target: by at least a quarter).",
            fh.rms("vy_old") < fh.rms("E1_vy") and fh.rms("vy_new") <= 0.75 * fh.rms("vy_old"),
            f"v_y RMS E1 {fh.rms('E1_vy'):.2f}, old {fh.rms('vy_old'):.2f}, new "
            f"{fh.rms('vy_new'):.2f} m/s ({100 * (1 - fh.rms('vy_new') / fh.rms('vy_old')):.0f}"
            " % lower than old)",
        )
    )
    out.append(
        (
            "6. The 1-DOF model is the more robust choice; a roll-rate sensor matters in the "
            "non-linear range.",
            fh.rms("E2_phi") < fh.rms("E1_phi") and fh.rms("E2_p") < fh_ng.rms("E4_p"),
            f"fishhook roll RMS: 1-DOF E2 {fh.rms('E2_phi'):.3f} vs 3-DOF E1 "
            f"{fh.rms('E1_phi'):.3f} deg; roll rate with gyro (E2) {fh.rms('E2_p'):.3f} vs "
            f"without (E4) {fh_ng.rms('E4_p'):.3f} deg/s",
        )
    )
    return out


def targets(rows: list[Row]) -> list[tuple[str, bool, str]]:
    """The accuracy targets, each checked on the computed figures: (target, met, figure)."""
    by = {(r.scenario, r.gyro): r for r in rows}
    out = []
    lin, lin_ng = by[("linear", True)], by[("linear", False)]
    yaw = lin.evaluation.figure("E1_r")
    out += [
        (
            "linear, gyro: primary roll (E5) RMS <= 0.06 deg",
            lin.rms("E5_phi") <= 0.06,
            f"{lin.rms('E5_phi'):.3f} deg",
        ),
        (
            "linear, gyro: roll rate (E5) RMS <= 0.2 deg/s",
            lin.rms("E5_p") <= 0.2,
            f"{lin.rms('E5_p'):.3f} deg/s",
        ),
        (
            "linear, gyro: v_y (E6) RMS <= 0.03 m/s",
            lin.rms("E6_vy") <= 0.03,
            f"{lin.rms('E6_vy'):.3f} m/s",
        ),
        (
            "linear: E1 yaw rate RMS within 5 % of its peak",
            yaw.rms <= 0.05 * yaw.truth_peak,
            f"{100 * yaw.rms / yaw.truth_peak:.1f} %",
        ),
        (
            "linear, no gyro: roll (E5) RMS <= 0.08 deg",
            lin_ng.rms("E5_phi") <= 0.08,
            f"{lin_ng.rms('E5_phi'):.3f} deg",
        ),
    ]
    for gyro in (True, False):
        fh = by[("fishhook", gyro)]
        tag = "gyro" if gyro else "no gyro"
        out += [
            (
                f"fishhook, {tag}: roll (E5) RMS <= 0.12 deg",
                fh.rms("E5_phi") <= 0.12,
                f"{fh.rms('E5_phi'):.3f} deg",
            ),
            (
                f"fishhook, {tag}: roll rate (E5) RMS <= 0.3 deg/s",
                fh.rms("E5_p") <= 0.3,
                f"{fh.rms('E5_p'):.3f} deg/s",
            ),
            (
                f"fishhook, {tag}: v_y (E6) RMS <= 1.0 m/s",
                fh.rms("E6_vy") <= 1.0,
                f"{fh.rms('E6_vy'):.3f} m/s",
            ),
        ]
    for r in rows:
        tag = f"{r.scenario}, {'gyro' if r.gyro else 'no gyro'}"
        roll_name, roll = r.best(PAPER_ROLL if r.gyro else PAPER_ROLL_NO_GYRO)
        vy_name, vy = r.best(PAPER_VY)
        out.append(
            (
                f"{tag}: E5 roll beats the paper's best",
                r.rms("E5_phi") < roll,
                f"E5 {r.rms('E5_phi'):.3f} vs {roll_name} {roll:.3f} deg",
            )
        )
        out.append(
            (
                f"{tag}: E6 v_y beats the paper's best",
                r.rms("E6_vy") < vy,
                f"E6 {r.rms('E6_vy'):.3f} vs {vy_name} {vy:.3f} m/s",
            )
        )
        w = r.evaluation.warning
        if r.lifted:
            out.append(
                (
                    f"{tag}: WARNING or higher before the first wheel lift",
                    w.lead_warning is not None and w.lead_warning > 0,
                    f"lead {_fmt(w.lead_warning, ' s')}",
                )
            )
        if r.scenario in ("linear", "straight"):
            out.append(
                (f"{tag}: nothing above NONE", w.max_level == "NONE", f"highest {w.max_level}")
            )
    return out


def results_markdown(
    rows: list[Row], calibration_report: str, vehicle: VehicleParams, timings: dict[str, float]
) -> str:
    parts = [
        "# Results on the reference simulator",
        "",
        "Made by `scripts/reproduce-paper` (every figure below is computed by it; nothing is "
        "typed in). Plant: CommonRoad multi-body model, VW Vanagon (parameter set 3); "
        "default sensor model (yaw gyro bias 0.3 deg/s, noise 0.2 deg/s; accelerometer bias "
        "0.05 m/s^2, noise 0.08 m/s^2; roll gyro bias 0.2 deg/s, noise 0.2 deg/s; wheel speed "
        f"noise 0.05 km/h; timestamps +/-0.3 ms), sensor seed {EVALUATION_SEED}. The estimators "
        f"use the vehicle calibrated by `rollcan calibrate` on a separate linear-range log "
        f"(sensor seed {CALIBRATION_SEED}), not the plant's parameters. Errors leave out the "
        f"first {SKIP:g} s of each log.",
        "",
        "E1-E4 are the paper's estimators; E5 (1-DOF roll KF with gyro and accelerometer bias "
        "states) and E6 (v_y integration anchored to E3 in the linear range) are rollcan's.",
        "",
        "## Headline",
        "",
        headline_table(rows),
        "",
        "## The paper's findings",
        "",
    ]
    for claim, holds, why in findings(rows):
        parts.append(f"- {'holds' if holds else 'DOES NOT HOLD'}: {claim} {why}.")
    met = targets(rows)
    parts += [
        "",
        f"## Targets: {sum(ok for _, ok, _ in met)} of {len(met)} met",
        "",
        "| target | met | figure |",
        "|---|---|---|",
    ]
    parts += [f"| {name} | {'yes' if ok else '**no**'} | {fig} |" for name, ok, fig in met]
    parts += ["", "## Rollover warning", "", warning_table(rows), "", "## Calibration", ""]
    parts += ["```", calibration_report.strip(), "```", "", "## Every estimator", ""]
    for r in rows:
        title = f"{r.scenario}, {'with' if r.gyro else 'without'} roll-rate gyro"
        parts += [format_table(r.evaluation, title), ""]
        if r.gyro:
            parts += [f"![{r.scenario}](figures/{r.scenario}.png)", ""]
    parts += ["## Simulation time", ""]
    parts += [f"- {name}: {seconds:.0f} s" for name, seconds in timings.items()]
    return "\n".join(parts) + "\n"
