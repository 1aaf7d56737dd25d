"""The simulator's vehicles' data sheets, and the vehicle files shipped from them."""

import pytest

from rollcan.resources import package_data
from rollcan.sim.spec_sheets import SLUGS, spec_sheet
from rollcan.spec_sheet import load_spec, vehicle_from_spec
from rollcan.vehicle import load_vehicle

VEHICLES = package_data() / "vehicles"


@pytest.mark.parametrize("vehicle", sorted(SLUGS))
def test_shipped_files_are_the_simulators_data_sheets_and_their_derivation(vehicle):
    spec = load_spec(VEHICLES / f"{SLUGS[vehicle]}.spec.toml")
    assert spec == spec_sheet(vehicle)
    assert load_vehicle(VEHICLES / f"{SLUGS[vehicle]}.toml") == vehicle_from_spec(spec)


def test_driven_axles_follow_the_engine_torque_split():
    assert spec_sheet(1).driven_axle == "front"  # Ford Escort
    assert spec_sheet(2).driven_axle == "rear" and spec_sheet(3).driven_axle == "rear"
