"""rollcan commission on the reference simulator: wrong configs found, fixed, and the fix
passing; correct configs passing.

Each wrong config is the project DBC's built-in mapping with one error put in
(`WRONG`), on short drives of two vehicles (40 s of the linear drive on the Ford Escort,
40 s of the multisine drive on the VW Vanagon), simulated once and kept in pytest's
cache keyed by the simulator's sources. The slow sweep runs every case on all three
vehicles and both drives, and the correct config on the full scenarios.
"""

from __future__ import annotations

import hashlib
import json
import math
import tomllib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pytest

import rollcan.sim
from rollcan.cli import main
from rollcan.gateway.config import load_config, project_mapping_tables
from rollcan.offline.commission.analysis import Report, commission
from rollcan.offline.commission.findings import Status
from rollcan.offline.commission.fix import MARK, fixed_text, table_text
from rollcan.resources import package_data
from rollcan.sim.sensors import SensorModel
from rollcan.vehicle import load_vehicle

VEHICLES = {1: "ford-escort", 2: "bmw-320i", 3: "vw-vanagon"}
DRIVES = {"linear": 40.0, "linear-multisine": 40.0}
QUICK = [(1, "linear"), (3, "linear-multisine")]
"""(vehicle, drive) pairs of the default suite: two vehicles, two drives."""
RATIO_ERROR = 1.2
"""The vehicle file's steering ratio in the ratio case, times the true one (20 % off)."""
OFFSET_DEG = 5.0
"""The steering offset put in, deg at the handwheel."""
BIAS_DEG = 1.0
"""The yaw-rate bias put in, deg/s."""


def _sim_key() -> str:
    """Hash of the simulator's sources: a changed plant or sensor model regenerates."""
    digest = hashlib.sha256()
    for path in sorted(Path(rollcan.sim.__file__).parent.glob("*.py")):
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


@pytest.fixture(scope="session")
def drive_log(request: pytest.FixtureRequest) -> Callable[[int, str], Path]:
    """drive_log(vehicle, drive) -> a short simulated drive's log, made once."""
    from rollcan.sim import manoeuvres as m
    from rollcan.sim.plant import Plant, PlantConfig
    from rollcan.sim.run import simulate
    from rollcan.sim.scenarios import ScenarioRun, write_scenario
    from rollcan.sim.truth import truth_from_trajectory

    root = request.config.cache.mkdir(f"rollcan-commission-{_sim_key()}")

    def get(vehicle: int, drive: str) -> Path:
        out = root / f"{drive}-{vehicle}"
        log = out / f"{drive}.log"
        if not log.is_file():
            plant = Plant(PlantConfig(vehicle=vehicle))
            wheelbase = plant.p.a + plant.p.b
            duration = DRIVES[drive]
            man = (
                m.linear(wheelbase, duration=duration)
                if drive == "linear"
                else m.linear_multisine(wheelbase, duration=duration)
            )
            traj = simulate(plant, man)
            run = ScenarioRun(
                drive, man, plant, truth_from_trajectory(traj, plant.p.R_w), traj.ended, None
            )
            write_scenario(run, out, seed=vehicle)
        return log

    return get


def vehicle_file(vehicle: int) -> Path:
    return package_data() / "vehicles" / f"{VEHICLES[vehicle]}.toml"


def _swap(tables: dict, pairs: tuple[tuple[str, str], ...]) -> None:
    for a, b in pairs:
        tables[a]["signal"], tables[b]["signal"] = tables[b]["signal"], tables[a]["signal"]


@dataclass(frozen=True)
class Case:
    """A wrong config: what is put in, and the finding that must come out (its check,
    and per input the correction factor and offset it must make, or the rename)."""

    name: str
    check: str
    factor: dict[str, float] | None = None
    offset: dict[str, float] | None = None
    renames: dict[str, str] | None = None


def _cases() -> dict[str, Case]:
    deg = math.pi / 180.0
    bias = SensorModel().yaw_bias  # the simulated gyro's own, deg/s, found on top
    ratio = load_vehicle(vehicle_file(3)).steering_ratio
    cases = [
        Case(f"flip-{n}", f"{n}.scale", factor={n: -1.0})
        for n in ("delta_f", "yaw_rate", "ay_m", "ax_m", "roll_rate")
    ]
    cases += [
        Case(f"flip-{w}", f"{w}.scale", factor={w: -1.0})
        for w in ("wheel_fl", "wheel_fr", "wheel_rl", "wheel_rr")
    ]
    wheels = ("wheel_fl", "wheel_fr", "wheel_rl", "wheel_rr")
    cases += [
        Case("kmh-as-ms", "v.scale", factor=dict.fromkeys(wheels, 1 / 3.6)),
        Case("rad-for-deg-delta_f", "delta_f.scale", factor={"delta_f": deg}),
        Case("rad-for-deg-yaw_rate", "yaw_rate.scale", factor={"yaw_rate": deg}),
        Case("rad-for-deg-roll_rate", "roll_rate.scale", factor={"roll_rate": deg}),
        Case(
            "swap-rear",
            "wheels.swap_rear",
            renames={"wheel_rl": "wheel_rr", "wheel_rr": "wheel_rl"},
        ),
        Case(
            "swap-front",
            "wheels.swap_front",
            renames={"wheel_fl": "wheel_fr", "wheel_fr": "wheel_fl"},
        ),
        Case(
            "swap-front-rear",
            "wheels.front_rear",
            renames={
                "wheel_fl": "wheel_rl",
                "wheel_rl": "wheel_fl",
                "wheel_fr": "wheel_rr",
                "wheel_rr": "wheel_fr",
            },
        ),
        Case("ratio-20pct", "delta_f.scale", factor={"delta_f": RATIO_ERROR}),
        Case(
            "steering-offset",
            "delta_f.offset",
            offset={"delta_f": -math.radians(OFFSET_DEG) / ratio},
        ),
        Case("yaw-bias", "yaw_rate.bias", offset={"yaw_rate": -(BIAS_DEG + bias) * deg}),
    ]
    return {c.name: c for c in cases}


CASES = _cases()


def wrong_config(case: str, vehicle: int, folder: Path) -> Path:
    """The built-in mapping with case `case`'s error, as the user would write it."""
    tables = {n: dict(t) for n, t in project_mapping_tables().items()}
    vfile = vehicle_file(vehicle)
    ratio = load_vehicle(vfile).steering_ratio
    if case.startswith("flip-"):
        tables[case[5:]]["scale"] = -1.0
    elif case == "kmh-as-ms":
        for w in ("wheel_fl", "wheel_fr", "wheel_rl", "wheel_rr"):
            tables[w]["unit"] = "m/s"
    elif case.startswith("rad-for-deg-"):
        name = case[len("rad-for-deg-") :]
        tables[name]["unit"] = tables[name]["unit"].replace("deg", "rad")
    elif case == "swap-rear":
        _swap(tables, (("wheel_rl", "wheel_rr"),))
    elif case == "swap-front":
        _swap(tables, (("wheel_fl", "wheel_fr"),))
    elif case == "swap-front-rear":
        _swap(tables, (("wheel_fl", "wheel_rl"), ("wheel_fr", "wheel_rr")))
    elif case == "ratio-20pct":
        text = vfile.read_text().replace(
            f"steering_ratio = {ratio}", f"steering_ratio = {ratio * RATIO_ERROR}"
        )
        assert text != vfile.read_text()
        vfile = folder / "vehicle.toml"
        vfile.write_text(text)
    elif case == "steering-offset":
        tables["delta_f"]["offset"] = math.radians(OFFSET_DEG) / ratio
    elif case == "yaw-bias":
        tables["yaw_rate"]["offset"] = math.radians(BIAS_DEG)
    else:
        assert case == "correct"
    path = folder / f"{case}.toml"
    body = "\n".join(f"# the {n} input\n" + table_text(n, t) for n, t in tables.items())
    path.write_text(f"# {case}: a user's config\nvehicle = {json.dumps(str(vfile))}\n\n{body}")
    return path


def _problems(report: Report) -> list[str]:
    return [f"{f.check}: {f.message}" for f in report.problems]


def check_case(case: Case, log: Path, config: Path, out: Path) -> Report:
    """Commission `config` on `log`: the case's finding with its evidence and correction;
    then the written fix commissioned again: no problem."""
    report = commission(log, load_config(config))
    found = [f for f in report.problems if f.check == case.check]
    assert found, _problems(report)
    finding = found[0]
    assert finding.evidence, finding
    assert finding.confidence in ("high", "medium"), finding
    others = [f for f in report.problems if f.check != case.check]
    assert all(".rejected." in f.check for f in others), _problems(report)
    for name, factor in (case.factor or {}).items():
        got = report.corrections[name].factor
        assert got == pytest.approx(factor, rel=0.06), (name, got, finding.message)
    for name, offset in (case.offset or {}).items():
        got = report.corrections[name].offset
        assert got == pytest.approx(offset, rel=0.15), (name, got, finding.message)
    assert report.renames == (case.renames or {})
    changed = set(case.factor or {}) | set(case.offset or {})
    assert set(report.corrections) == changed
    text = fixed_text(config.read_text(), report, load_config(config), config.parent)
    out.write_text(text)
    again = commission(log, load_config(out))
    assert not again.problems, _problems(again)
    return report


@pytest.mark.parametrize("vehicle,drive", QUICK)
def test_a_correct_config_has_no_finding(
    vehicle: int, drive: str, drive_log: Callable[[int, str], Path], tmp_path: Path
) -> None:
    report = commission(
        drive_log(vehicle, drive), load_config(wrong_config("correct", vehicle, tmp_path))
    )
    assert report.consistent, _problems(report)
    assert not report.corrections and not report.renames
    judged = {f.check for f in report.findings if f.status is Status.OK}
    # every kinematic check had the excitation to say so
    assert {
        "relation.lat",
        "relation.yaw_rear",
        "relation.long",
        "relation.roll",
        "delta_f.scale",
        "delta_f.offset",
        "yaw_rate.bias",
        "wheels.front_rear",
    } <= judged


@pytest.mark.parametrize("vehicle,drive", QUICK)
@pytest.mark.parametrize("case", list(CASES))
def test_a_wrong_config_is_found_and_fixed(
    case: str, vehicle: int, drive: str, drive_log: Callable[[int, str], Path], tmp_path: Path
) -> None:
    check_case(
        CASES[case],
        drive_log(vehicle, drive),
        wrong_config(case, vehicle, tmp_path),
        tmp_path / "fixed.toml",
    )


@pytest.mark.slow
@pytest.mark.parametrize("vehicle", list(VEHICLES))
@pytest.mark.parametrize("drive", list(DRIVES))
def test_every_case_on_every_vehicle_and_drive(
    vehicle: int, drive: str, drive_log: Callable[[int, str], Path], tmp_path: Path
) -> None:
    log = drive_log(vehicle, drive)
    assert commission(log, load_config(wrong_config("correct", vehicle, tmp_path))).consistent
    for name, case in CASES.items():
        folder = tmp_path / name
        folder.mkdir()
        check_case(case, log, wrong_config(name, vehicle, folder), folder / "fixed.toml")
