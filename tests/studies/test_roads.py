"""The tilted-road study on three vehicles with their calibrated vehicle files, with and
without a roll gyro: every figure computed here from the simulator's truth, every target of
docs/roads.md asserted; the ones rollcan misses are pinned at their measured figure (they
may get at most 10 % worse) and listed in docs/roads.md. (scripts/reproduce-roads runs the
data-sheet files too.)"""

from __future__ import annotations

import pytest

from rollcan.studies.accuracy import VEHICLES
from rollcan.studies.roads import run_road_study

pytestmark = pytest.mark.slow

MISSED: dict[tuple[int, str, str, str], float] = {
    # (vehicle, sensors, scenario, figure): the figure measured when it was pinned. None
    # now: the bank without a gyro lagged the banked roads' ramps by up to 2 deg until its
    # low-pass was made faster (0.35 s) and a manoeuvre's onset undone.
}


@pytest.fixture(scope="module")
def rows(tmp_path_factory):
    return run_road_study(
        tmp_path_factory.mktemp("roads"), vehicle_files=("calibrated",), log=lambda _t: None
    )


def test_every_road_target_is_met_or_pinned_at_its_measured_figure(rows):
    assert {r.vehicle for r in rows} == set(VEHICLES) and len(rows) == 3 * 4 * 2
    refused = []
    for r in rows:
        for miss in r.misses():
            name = miss.split()[0]
            pin = MISSED.get((r.vehicle, r.sensors, r.scenario, name))
            if pin is None or getattr(r, name) > 1.1 * pin:
                refused.append((r.vehicle, r.sensors, r.scenario, miss, pin))
    assert not refused


def test_the_bank_is_read_on_the_banked_roads_and_not_on_the_level_one(rows):
    """The bank's own figures against a plain 'no bank' (RMS of the truth's bank): the
    estimate must explain most of the bank where there is one."""
    for r in rows:
        if r.scenario in ("cross-slope", "banked-curve", "mountain-road"):
            assert r.bank_rms < 0.5 * r.true_bank_rms, r
