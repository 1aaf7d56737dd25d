"""The tilted-road study on three vehicles with their calibrated vehicle files, with and
without a roll gyro: every figure computed here from the simulator's truth, every target of
docs/roads.md asserted; the ones rollcan misses are pinned at their measured figure (they
may get at most 10 % worse) and listed in docs/roads.md. (scripts/reproduce-roads runs the
data-sheet files too.)"""

from __future__ import annotations

import pytest

from rollcan.offline.road_study import run_road_study
from rollcan.offline.study import VEHICLES

pytestmark = pytest.mark.slow

MISSED: dict[tuple[int, str, str, str], float] = {
    # (vehicle, sensors, scenario, figure): the figure measured when it was pinned.
    # Without a roll gyro the bank is the kinematic residual's low-pass alone: where the
    # mountain road's bank ramps by 5 deg it lags by up to 2 deg, and on the banked curve's
    # 7 deg ramps by about 1.5 (with a gyro: 1.0 and 0.5).
    (1, "no gyro", "banked-curve", "bank_max"): 1.51,
    (1, "no gyro", "mountain-road", "bank_max"): 1.93,
    (2, "no gyro", "banked-curve", "bank_max"): 1.54,
    (2, "no gyro", "mountain-road", "bank_rms"): 0.521,
    (2, "no gyro", "mountain-road", "bank_max"): 1.97,
    (3, "no gyro", "banked-curve", "bank_max"): 1.53,
    (3, "no gyro", "mountain-road", "bank_rms"): 0.505,
    (3, "no gyro", "mountain-road", "bank_max"): 1.94,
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
