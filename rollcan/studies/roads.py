"""The tilted-road study: three vehicles on banked, cross-sloped and graded roads.

    rows = run_road_study(out_dir)      # scripts/reproduce-roads

Each road scenario (rollcan.sim.manoeuvres: cross-slope, banked-curve, grade, mountain-road)
is simulated once per CommonRoad vehicle, measured with and without a roll-rate gyro
(sensor seed 2), replayed with the default configuration and each shipped vehicle file
(the data sheet and the calibrated one) and compared with the truth after the first
`SKIP` s. `check` says which of docs/roads.md's targets a row meets.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from rollcan.gateway.config import default_config
from rollcan.offline.evaluate import Evaluation, evaluate, read_columns, true_ltr
from rollcan.offline.replay import replay
from rollcan.resources import package_data
from rollcan.studies.accuracy import VEHICLE_NAMES, VEHICLES, sensor_model, simulated
from rollcan.studies.pool import map_parts, portable_log
from rollcan.vehicle import load_vehicle

ROAD_SCENARIOS = ("cross-slope", "banked-curve", "grade", "mountain-road")
SENSOR_SETS = ("gyro", "no gyro")
VEHICLE_FILES = {"data sheet": "{slug}.toml", "calibrated": "{slug}.calibrated.toml"}
SEED = 2
SKIP = 2.0
"""s left out at the start (the filters, the yaw gyro's bias and the bank start from zero)."""

TARGETS = {
    # (figure, limit): the targets for the tilted roads
    "vy_rms": 0.10,  # m/s
    "vy_max": 0.4,
    "phi_rms": 0.08,  # deg, roll relative to the road
    "phi_max": 0.4,
    "bank_rms": 0.5,  # deg
    "bank_max": 1.5,
    "level": 0,  # no warning level raised (the true |LTR| stays below 0.5)
}
GRADE_TARGETS = {"vx_rms": 0.10, "phi_rms": 0.06}


@dataclass(frozen=True)
class RoadRow:
    """One replay's figures: m/s for v, deg for roll and bank, the highest level entered
    and the truth's peak |LTR|."""

    vehicle: int
    vehicle_file: str
    sensors: str
    scenario: str
    vy_rms: float
    vy_max: float
    phi_rms: float
    phi_max: float
    bank_rms: float
    bank_max: float
    vx_rms: float
    level: int
    true_ltr_peak: float
    true_bank_rms: float
    """deg: the truth's bank, RMS after `SKIP` (what reading no bank at all would miss)."""

    def misses(self) -> list[str]:
        """The targets this row misses, each with its figure and limit."""
        targets = GRADE_TARGETS if self.scenario == "grade" else TARGETS
        return [
            f"{name} {getattr(self, name):.3g} > {limit:g}"
            for name, limit in targets.items()
            if getattr(self, name) > limit
        ]


def _row(
    vehicle: int, vehicle_file: str, sensors: str, scenario: str, ev: Evaluation, level: int,
    ltr_peak: float, bank_rms: float,
) -> RoadRow:  # fmt: skip
    def fig(column: str) -> tuple[float, float]:
        f = ev.figure(column)
        return f.rms, f.max

    vy, phi, bank = fig("vy"), fig("phi"), fig("bank")
    return RoadRow(
        vehicle, vehicle_file, sensors, scenario, *vy, *phi, *bank, fig("vx")[0], level,
        ltr_peak, bank_rms,
    )  # fmt: skip


def run_road_study(
    out_dir: str | Path,
    vehicles: Iterable[int] = tuple(VEHICLES),
    scenarios: Iterable[str] = ROAD_SCENARIOS,
    vehicle_files: Iterable[str] = tuple(VEHICLE_FILES),
    sensor_sets: Iterable[str] = SENSOR_SETS,
    log: Callable[[str], None] = print,
    workers: int | None = None,
) -> list[RoadRow]:
    """Simulate, replay and evaluate into `out_dir`; one RoadRow per replay, in the order
    of vehicles, scenarios, sensor sets and vehicle files. Each vehicle on each road on
    up to `workers` processes (default: `study_workers`)."""
    part = functools.partial(
        _road,
        out=Path(out_dir),
        vehicle_files=tuple(vehicle_files),
        sensor_sets=tuple(sensor_sets),
        log=portable_log(log),
    )
    roads = [(v, s) for v in vehicles for s in scenarios]
    return [row for rows in map_parts(part, roads, workers) for row in rows]


def _road(
    road: tuple[int, str],
    out: Path,
    vehicle_files: tuple[str, ...],
    sensor_sets: tuple[str, ...],
    log: Callable[[str], None],
) -> list[RoadRow]:
    """One vehicle on one road scenario: its replays' rows."""
    from rollcan.sim.canlog import encode_frames, write_log
    from rollcan.sim.sensors import sample
    from rollcan.sim.truth import write_truth_csv

    vehicle, scenario = road
    slug = VEHICLES[vehicle]
    base = default_config()
    log(f"{VEHICLE_NAMES[vehicle]}: {scenario} ...")
    folder = out / slug / scenario
    folder.mkdir(parents=True, exist_ok=True)
    run = simulated(scenario, vehicle)
    truth = folder / "truth.csv"
    write_truth_csv(truth, run.truth)
    columns = read_columns(truth)
    ltr_peak = float(np.max(np.abs(true_ltr(columns))))
    after = columns["t"] >= columns["t"][0] + SKIP
    bank_rms = float(np.degrees(np.sqrt(np.mean(columns["bank"][after] ** 2))))
    rows: list[RoadRow] = []
    for sensors in sensor_sets:
        tag = sensors.replace(" ", "-")
        log_path = folder / f"{tag}.log"
        write_log(log_path, encode_frames(sample(run.truth, sensor_model(sensors), SEED)))
        for vehicle_file in vehicle_files:
            path = package_data() / "vehicles" / VEHICLE_FILES[vehicle_file].format(slug=slug)
            config = replace(base, vehicle=load_vehicle(path))
            replay_dir = folder / f"replay-{vehicle_file.replace(' ', '-')}-{tag}"
            replay(log_path, replay_dir, config, progress=None)
            estimates = replay_dir / "estimates.csv"
            ev = evaluate(estimates, truth, skip=SKIP, config=base.estimator)
            level = int(read_columns(estimates)["warning_level"].max())
            figures = (ev, level, ltr_peak, bank_rms)
            rows.append(_row(vehicle, vehicle_file, sensors, scenario, *figures))
    return rows


def report(rows: list[RoadRow]) -> str:
    """docs/roads.md's figures: one table row per replay, then every miss."""
    lines = [
        "| vehicle | vehicle file | sensors | scenario | v_y RMS / max (m/s) | roll RMS / max "
        "(deg) | bank RMS / max (deg) | true bank RMS (deg) | v_x RMS (m/s) | level | true "
        "peak LTR |",
        "|---|---|---|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {VEHICLE_NAMES[r.vehicle]} | {r.vehicle_file} | {r.sensors} | {r.scenario} | "
            f"{r.vy_rms:.3f} / {r.vy_max:.2f} | {r.phi_rms:.3f} / {r.phi_max:.2f} | "
            f"{r.bank_rms:.2f} / {r.bank_max:.2f} | {r.true_bank_rms:.2f} | {r.vx_rms:.3f} | "
            f"{r.level} | "
            f"{r.true_ltr_peak:.2f} |"
        )
    misses = [(r, m) for r in rows for m in r.misses()]
    met = sum(1 for r in rows if not r.misses())
    lines += ["", f"{met} of {len(rows)} replays meet every target of their scenario."]
    if misses:
        lines += ["", "Missed:", ""]
        lines += [
            f"- {VEHICLE_NAMES[r.vehicle]}, {r.vehicle_file}, {r.sensors}, {r.scenario}: {m}"
            for r, m in misses
        ]
    return "\n".join(lines) + "\n"
