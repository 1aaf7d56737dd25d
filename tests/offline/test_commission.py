"""rollcan commission on the reference simulator: wrong configs found, fixed, and the fix
passing; correct configs passing.

Each wrong config is the project DBC's built-in mapping with one error put in
(`WRONG`), on short drives of two vehicles (40 s of the linear drive on the Ford Escort,
40 s of the multisine drive on the VW Vanagon), simulated once and kept in pytest's
cache keyed by the simulator's sources. The slow sweep runs every case on the other four
pairs of the three vehicles and both drives, the correct config on the full scenarios of
all three vehicles (tilted roads among them), and the wrong configs the lateral relation
and the steering fit judge on the banked curve and the mountain road.
"""

from __future__ import annotations

import json
import math
import tomllib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pytest

from rollcan.cli import main
from rollcan.gateway.config import load_config, project_mapping_tables
from rollcan.offline.commission.analysis import Report, commission
from rollcan.offline.commission.findings import Status
from rollcan.offline.commission.fix import MARK, fixed_text, table_text
from rollcan.offline.commission.relations import TOLERANCE
from rollcan.resources import package_data
from rollcan.sim.sensors import SensorModel
from rollcan.vehicle import load_vehicle
from tests.sim_cache import sim_key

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


@pytest.fixture(scope="session")
def drive_log(request: pytest.FixtureRequest) -> Callable[[int, str], Path]:
    """drive_log(vehicle, drive) -> a short simulated drive's log, made once."""
    from rollcan.sim import manoeuvres as m
    from rollcan.sim.plant import Plant, PlantConfig
    from rollcan.sim.run import simulate
    from rollcan.sim.scenarios import ScenarioRun, write_scenario
    from rollcan.sim.truth import truth_from_trajectory

    root = request.config.cache.mkdir(f"rollcan-commission-{sim_key()}")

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


SE_OF = {"delta_f.offset": "offset_se", "yaw_rate.bias": "bias_se"}
"""The evidence key of the standard error of an offset finding's estimate."""


def check_case(case: Case, log: Path, config: Path, out: Path, vehicle: int) -> Report:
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
        if case.name == "ratio-20pct":  # against the model's own gain on the correct config
            correct = commission(log, load_config(wrong_config("correct", vehicle, out.parent)))
            factor *= next(f for f in correct.findings if f.check == "delta_f.scale").evidence[
                "beta"
            ]
            assert got == pytest.approx(factor, rel=0.02), (name, got, finding.message)
        else:  # a sign or unit error: exactly
            assert got == pytest.approx(factor, rel=1e-9), (name, got, finding.message)
    for name, offset in (case.offset or {}).items():
        got = report.corrections[name].offset
        se = finding.evidence[SE_OF[case.check]]
        assert abs(got - offset) < 4 * se, (name, got, offset, se, finding.message)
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
        vehicle,
    )


@pytest.mark.slow
@pytest.mark.parametrize(
    "vehicle,drive",
    [(v, d) for d in DRIVES for v in VEHICLES if (v, d) not in QUICK],  # QUICK: above
)
def test_every_case_on_every_vehicle_and_drive(
    vehicle: int, drive: str, drive_log: Callable[[int, str], Path], tmp_path: Path
) -> None:
    log = drive_log(vehicle, drive)
    assert commission(log, load_config(wrong_config("correct", vehicle, tmp_path))).consistent
    for name, case in CASES.items():
        folder = tmp_path / name
        folder.mkdir()
        check_case(case, log, wrong_config(name, vehicle, folder), folder / "fixed.toml", vehicle)


def test_the_fix_changes_only_its_keys_and_keeps_the_rest(tmp_path: Path) -> None:
    from rollcan.offline.commission.findings import Correction

    config = wrong_config("flip-yaw_rate", 3, tmp_path)
    text = config.read_text()
    report = Report("drive.log", str(config), "van", 60.0)
    report.corrections = {
        "yaw_rate": Correction("yaw_rate", factor=-1.0, why="slope -1.0"),
        "delta_f": Correction("delta_f", offset=0.004, why="offset 0.004 rad"),
    }
    report.renames = {"wheel_rl": "wheel_rr", "wheel_rr": "wheel_rl"}
    fixed = fixed_text(text, report, load_config(config), tmp_path)
    old, new = tomllib.loads(text), tomllib.loads(fixed)
    assert new["inputs"]["yaw_rate"]["scale"] == 1.0  # -1 flipped back
    assert new["inputs"]["delta_f"]["offset"] == 0.004
    assert new["inputs"]["wheel_rl"] == old["inputs"]["wheel_rr"]
    assert new["inputs"]["wheel_rr"] == old["inputs"]["wheel_rl"]
    for name in set(old["inputs"]) - {"yaw_rate", "delta_f", "wheel_rl", "wheel_rr"}:
        assert new["inputs"][name] == old["inputs"][name]
    assert {k: v for k, v in new.items() if k != "inputs"} == {
        k: v for k, v in old.items() if k != "inputs"
    }
    # every line of the user's file is still there, in its order, but the replaced ones
    kept = [line for line in fixed.splitlines() if not line.startswith(MARK)]
    replaced = {"scale = -1.0", "[inputs.wheel_rl]", "[inputs.wheel_rr]"}
    assert [line for line in text.splitlines() if line not in replaced] == [
        line for line in kept if line not in replaced | {"scale = 1.0", "offset = 0.004"}
    ]
    assert f"{MARK} slope -1.0" in fixed and f"{MARK} offset 0.004 rad" in fixed


def test_a_config_without_inputs_gets_the_built_in_tables(tmp_path: Path) -> None:
    from rollcan.offline.commission.findings import Correction

    config = tmp_path / "gateway.toml"
    config.write_text("# mine\nrate_hz = 100.0\n")
    report = Report("drive.log", str(config), "van", 60.0)
    report.corrections = {"ay_m": Correction("ay_m", factor=-1.0, why="slope -1")}
    fixed = fixed_text(config.read_text(), report, load_config(config), tmp_path)
    assert fixed.startswith("# mine\nrate_hz = 100.0\n")
    inputs = tomllib.loads(fixed)["inputs"]
    assert set(inputs) == set(project_mapping_tables())
    assert inputs["ay_m"]["scale"] == -1.0
    assert load_config_text(fixed, tmp_path).inputs  # loads as a config


def load_config_text(text: str, folder: Path):
    path = folder / "check.toml"
    path.write_text(text)
    return load_config(path)


def test_a_drive_that_cannot_tell_says_so(
    scenario_files: Callable[..., object], tmp_path: Path
) -> None:
    log = scenario_files("straight").log  # type: ignore[attr-defined]
    report = commission(log, load_config(wrong_config("flip-yaw_rate", 3, tmp_path)))
    status = {f.check: f.status for f in report.findings}
    for check in ("relation.lat", "relation.yaw_rear", "delta_f.scale"):
        assert status[check] is Status.NO_EXCITATION, report.findings
    assert "yaw_rate" not in report.corrections  # no guess
    assert any("not enough excitation" in f.message for f in report.findings)


def test_a_wrong_period_and_a_missing_message(
    plant_run: Callable[[str], object], tmp_path: Path
) -> None:
    from rollcan.sim.scenarios import write_scenario

    files = write_scenario(
        plant_run("straight"),
        tmp_path / "sim",
        0,
        "log",  # type: ignore[arg-type]
        SensorModel(roll_rate=False),
    )
    config = wrong_config("correct", 3, tmp_path)
    config.write_text(
        config.read_text()
        .replace('signal = "YawRate"', 'signal = "YawRate"\nperiod = 0.05')
        .replace('signal = "LatAccel"', 'signal = "LatAccel"\nperiod = 0.05')
        .replace('signal = "LongAccel"', 'signal = "LongAccel"\nperiod = 0.05')
    )
    report = commission(files.log, load_config(config))
    problems = {f.check: f for f in report.problems}
    assert set(problems) >= {"IMU_YAW_ACCEL.period", "IMU_ROLL.frames", "roll_rate.fresh"}
    period = problems["IMU_YAW_ACCEL.period"].evidence["measured_period"]
    assert period == pytest.approx(SensorModel().imu_period, rel=0.05)
    assert report.corrections["yaw_rate"].period == pytest.approx(period, rel=1e-3)
    fixed = tomllib.loads(fixed_text(config.read_text(), report, load_config(config), tmp_path))
    assert fixed["inputs"]["ay_m"]["period"] == pytest.approx(period, rel=1e-3)


def test_the_command_line(drive_log: Callable[[int, str], Path], tmp_path: Path) -> None:
    log = drive_log(1, "linear")
    good = wrong_config("correct", 1, tmp_path)
    assert main(["commission", str(log), "--config", str(good)]) == 0
    bad = wrong_config("flip-ay_m", 1, tmp_path)
    fixed = tmp_path / "fixed.toml"
    assert main(["commission", str(log), "--config", str(bad), "-o", str(fixed)]) == 1
    assert tomllib.loads(fixed.read_text())["inputs"]["ay_m"]["scale"] == 1.0
    assert main(["commission", str(log), "--config", str(fixed)]) == 0
    assert main(["commission", str(log), "--config", str(bad), "-o", str(bad)]) == 2
    assert main(["commission", str(tmp_path / "none.log"), "--config", str(good)]) == 2
    broken = tmp_path / "broken.toml"
    broken.write_text("rate_hz = 'fast'\n")
    assert main(["commission", str(log), "--config", str(broken)]) == 2


def test_json_and_plot(
    drive_log: Callable[[int, str], Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("matplotlib")
    log = drive_log(1, "linear")
    bad = wrong_config("flip-roll_rate", 1, tmp_path)
    status = main(
        ["commission", str(log), "--config", str(bad), "--json", "--plot", str(tmp_path / "plots")]
    )
    assert status == 1
    out = json.loads(capsys.readouterr().out)
    assert out["consistent"] is False and out["problems"] == 1
    finding = next(f for f in out["findings"] if f["status"] == "problem")
    assert finding["check"] == "roll_rate.scale"
    assert finding["evidence"]["relations"]["roll"]["slope"] < 0
    assert out["corrections"]["roll_rate"]["factor"] == -1.0
    assert (tmp_path / "plots" / "commission.png").stat().st_size > 1000


ORDINARY = (
    "linear",
    "linear-multisine",
    "dlc",
    "fishhook",
    "j-turn",
    "sine-dwell",
    "straight",
    "cross-slope",
    "banked-curve",
    "grade",
    "mountain-road",
    "parking",
)
"""The scenarios a correct config is run on (every vehicle, full length; parking: turns at
full lock, where the front axle runs faster than the rear by the turn's geometry)."""


@pytest.fixture(scope="session")
def scenario_log(
    request: pytest.FixtureRequest, shared_simulator_runs: Path
) -> Callable[[int, str], Path]:
    """scenario_log(vehicle, name) -> the full scenario's log on that vehicle (sensor seed
    0), kept in pytest's cache keyed by the simulator's sources."""
    from rollcan.sim.scenarios import run_scenario, write_scenario

    root = request.config.cache.mkdir(f"rollcan-commission-scenarios-{sim_key()}")

    def get(vehicle: int, name: str) -> Path:
        out = root / f"{name}-{vehicle}"
        log = out / f"{name}.log"
        if not log.is_file():
            write_scenario(run_scenario(name, vehicle, cache=shared_simulator_runs), out, 0)
        return log

    return get


@pytest.mark.slow
@pytest.mark.parametrize("vehicle", list(VEHICLES))
@pytest.mark.parametrize("scenario", ORDINARY)
def test_a_correct_config_has_no_finding_on_any_scenario(
    scenario: str, vehicle: int, scenario_log: Callable[[int, str], Path], tmp_path: Path
) -> None:
    log = scenario_log(vehicle, scenario)
    report = commission(log, load_config(wrong_config("correct", vehicle, tmp_path)))
    assert report.consistent, _problems(report)


@pytest.mark.slow
def test_a_banked_curve_is_explained_by_its_bank(
    scenario_log: Callable[[int, str], Path], tmp_path: Path
) -> None:
    """A 7 deg banked curve: gravity along the bank takes a third of a_y,m (a plain fit of
    a_y,m on v_x r reads 0.70), and the lateral relation's road term, a bank of at most
    8 deg, explains it at slope 1."""
    log = scenario_log(3, "banked-curve")
    report = commission(log, load_config(wrong_config("correct", 3, tmp_path)))
    assert report.consistent, _problems(report)
    assert not report.corrections and not report.renames
    lat = next(f for f in report.findings if f.check == "relation.lat")
    assert lat.status is Status.OK
    ev = lat.evidence
    assert ev["fit_slope"] < math.exp(-TOLERANCE["lat"])  # the plain fit alone would fail
    assert ev["road_slope"] == 1.0 and 5.0 < ev["road_bank_deg"] < 7.5
    assert 0.3 < ev["road_share_over_1deg"] < 0.6  # the cross slope and the banked curve
    assert "road bank" in lat.message


TILTED = ("banked-curve", "mountain-road")
LATERAL_CASES = ("flip-ay_m", "flip-yaw_rate", "kmh-as-ms", "rad-for-deg-yaw_rate")
"""The wrong configs the lateral relation judges: its road term must explain none."""
STEERING_CASES = ("ratio-20pct", "steering-offset", "yaw-bias")
"""The wrong configs of the steering fit: on the mountain road (speeds 13-19 m/s) it
measures the car's understeer and finds them."""


@pytest.mark.slow
@pytest.mark.parametrize("vehicle", list(VEHICLES))
@pytest.mark.parametrize("scenario", TILTED)
def test_a_wrong_config_on_a_tilted_road_is_found_and_fixed(
    scenario: str, vehicle: int, scenario_log: Callable[[int, str], Path], tmp_path: Path
) -> None:
    log = scenario_log(vehicle, scenario)
    cases = LATERAL_CASES + (STEERING_CASES if scenario == "mountain-road" else ())
    for name in cases:
        folder = tmp_path / name
        folder.mkdir()
        check_case(
            CASES[name], log, wrong_config(name, vehicle, folder), folder / "fixed.toml", vehicle
        )


def test_a_drive_shorter_than_the_averages_is_commissioned(
    scenario_files: Callable[..., object], tmp_path: Path
) -> None:
    """The fast rollover's 2.3 s: shorter than the 4 s grade window and the 2 s road term,
    which average over the drive instead (it was a traceback)."""
    log = scenario_files("fast-rollover").log  # type: ignore[attr-defined]
    report = commission(log, load_config(wrong_config("correct", 3, tmp_path)))
    assert report.consistent, _problems(report)
