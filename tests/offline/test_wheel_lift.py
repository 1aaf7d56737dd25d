"""A simulated wheel lift through replay: the rollover index and LTR stay within +-1, and
`wheel_lift` is raised with the estimated LTR at 1, in estimates.csv and in the warning
frame.

The scenario: the `rollover` fishhook on the van with 400 kg half a metre above its roof,
which lifts its inner wheels 0.74 s in and ends 0.1 s later (the plant is not valid after
lift-off), replayed with the default vehicle file (the unloaded van's data sheet). There
the moment balance of rollcan.estimation.rollover passes 1 about when the tyres lift and
goes on growing (to about 1.5) until the log ends: an unbounded index would follow it.
"""

from __future__ import annotations

import csv
import dataclasses
from pathlib import Path

import can
import cantools
import pytest

from rollcan.gateway.config import default_config, project_dbc_path
from rollcan.offline.replay import replay
from rollcan.sim.plant import Load
from rollcan.sim.scenarios import ScenarioFiles, run_scenario, write_scenario

WARNING_ID = 0x3A1
ROAD_TILT = (False, True)
"""Both settings of [estimator] road_tilt (on by default)."""


@pytest.fixture(scope="module")
def lifting(tmp_path_factory: pytest.TempPathFactory) -> ScenarioFiles:
    run = run_scenario("rollover", load=Load.on_roof(3, 400.0, 0.5))
    assert run.ended == "lift-off"
    return write_scenario(run, tmp_path_factory.mktemp("lift"), seed=3, fmt="log")


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open() as f:
        return list(csv.DictReader(f))


@pytest.mark.parametrize("road_tilt", ROAD_TILT, ids=lambda on: f"road_tilt={on}")
def test_after_lift_the_index_stays_within_one_and_wheel_lift_is_sent(
    lifting: ScenarioFiles, tmp_path: Path, road_tilt: bool
) -> None:
    config = default_config()
    config = dataclasses.replace(
        config, estimator=dataclasses.replace(config.estimator, road_tilt=road_tilt)
    )
    summary = replay(lifting.log, tmp_path, config, progress=None).as_dict()
    rows = _rows(tmp_path / "estimates.csv")
    assert len(rows) == summary["steps"]
    truth = _rows(lifting.truth)
    assert any(r["wheel_lift"] == "1" for r in truth)  # the tyres did lift

    index = [float(r["rollover_index"]) for r in rows]
    ltr = [float(r["ltr"]) for r in rows]
    lift = [r["wheel_lift"] == "1" for r in rows]
    assert max(map(abs, index)) <= 1.0
    assert max(map(abs, ltr)) <= 1.0
    # wheel_lift is raised exactly where the estimated LTR is at 1 (the first time it
    # gets there and every step it stays), and it is raised in this run
    assert lift == [abs(x) >= 1.0 for x in ltr]
    first = lift.index(True)
    assert all(abs(x) < 1.0 for x in ltr[:first])
    assert all(int(r["warning_level"]) == 3 for r, up in zip(rows, lift, strict=True) if up)

    # The warning frame of each step, decoded with cantools from the output log.
    db = cantools.database.load_file(project_dbc_path())
    out = [m for m in can.LogReader(tmp_path / "output.log") if m.arbitration_id == WARNING_ID]
    assert len(out) == len(rows)
    warnings = [db.decode_message(WARNING_ID, m.data, decode_choices=False) for m in out]
    assert [bool(w["WheelLift"]) for w in warnings] == lift
    assert max(abs(w["RolloverIndex"]) for w in warnings) <= 1.0
    for w, up, x in zip(warnings, lift, index, strict=True):
        assert w["RolloverIndex"] == pytest.approx(x, abs=0.0025)  # half the DBC's LSB
        if up:
            assert abs(w["RolloverIndex"]) == 1.0
            assert w["TimeToRollover"] == 0.0
            assert w["WarningLevel"] == 3
