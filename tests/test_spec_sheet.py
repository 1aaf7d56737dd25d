"""Vehicle files from data sheets: the derivation, validation, the CLI, the shipped files."""

import math
from dataclasses import asdict, replace

import pytest

from rollcan.cli import main
from rollcan.resources import package_data
from rollcan.spec_sheet import (
    SpecSheet,
    axle_roll_damping,
    axle_roll_stiffness,
    load_spec,
    spec_to_toml,
    vehicle_from_spec,
)
from rollcan.vehicle import ConfigError, G, VehicleParams, load_vehicle

VEHICLES = package_data() / "vehicles"
SPEC = load_spec(VEHICLES / "vw-vanagon.spec.toml")


def test_tyres_in_series_soften_the_roll_and_stiff_tyres_leave_the_springs():
    spring, bar, track = 30000.0, 20000.0, 1.5
    suspension = spring * track**2 / 2 + bar
    assert axle_roll_stiffness(spring, bar, 1e12, track) == pytest.approx(suspension)
    soft = axle_roll_stiffness(spring, bar, 2e5, track)
    tyres = 2e5 * track**2 / 2
    assert 1 / soft == pytest.approx(1 / suspension + 1 / tyres)
    assert axle_roll_damping(spring, bar, 2000.0, 1e12, track) == pytest.approx(2000.0 * 1.125)
    assert axle_roll_damping(spring, bar, 2000.0, 2e5, track) < 2000.0 * 1.125


def test_cornering_stiffness_is_the_coefficient_times_the_static_axle_load():
    v = vehicle_from_spec(SPEC)
    front_load = SPEC.mass * G * SPEC.b / (SPEC.a + SPEC.b)
    assert v.C_f == pytest.approx(SPEC.tyre_cornering_coefficient * front_load)
    assert v.C_f + v.C_r == pytest.approx(SPEC.tyre_cornering_coefficient * SPEC.mass * G)
    assert v.M_s + v.M_u == pytest.approx(SPEC.mass)


def test_the_default_vehicle_is_the_vanagon_data_sheet():
    derived, default = asdict(vehicle_from_spec(SPEC)), asdict(VehicleParams())
    for key, value in derived.items():
        if isinstance(value, float):
            assert default[key] == pytest.approx(value, rel=2e-3), key
        else:
            assert default[key] == value, key


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"mass": -1.0}, "mass"),
        ({"I_x": math.nan}, "I_x"),
        ({"driven_axle": "middle"}, "driven_axle"),
        ({"unsprung_mass_front": 2000.0}, "unsprung"),
    ],
)
def test_a_bad_data_sheet_names_the_key(change, message):
    with pytest.raises(ConfigError, match=message):
        replace(SPEC, **change)


def test_cli_writes_a_vehicle_file_that_loads_back(tmp_path, capsys):
    spec = tmp_path / "van.spec.toml"
    spec.write_text(spec_to_toml(SPEC))
    out = tmp_path / "van.toml"
    assert main(["vehicle-from-spec", str(spec), "-o", str(out)]) == 0
    assert load_vehicle(out) == vehicle_from_spec(SPEC)
    said = capsys.readouterr().out
    assert said.startswith(f"wrote {out}: the vehicle file of {vehicle_from_spec(SPEC).name!r}")
    assert f"derived from {spec}" in said and f'vehicle = "{out}"' in said
    spec.write_text(spec_to_toml(SPEC).replace("mass = ", "mass_kg = ", 1))
    assert main(["vehicle-from-spec", str(spec)]) == 2
    assert "unknown key" in capsys.readouterr().err


def test_spec_sheet_round_trips_through_toml(tmp_path):
    path = tmp_path / "spec.toml"
    sheet = replace(SPEC, name='a "quoted" van')
    path.write_text(spec_to_toml(sheet))
    assert load_spec(path) == sheet
    assert isinstance(load_spec(path), SpecSheet)
