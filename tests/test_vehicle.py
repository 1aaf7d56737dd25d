"""Vehicle parameters: validation with clear errors, TOML round trip."""

import pytest

from rollcan.vehicle import (
    ConfigError,
    DrivenAxle,
    G,
    RollCoefficients,
    VehicleParams,
    load_vehicle,
    vehicle_to_toml,
)


def test_default_is_valid_and_stable():
    v = VehicleParams()
    assert v.k_phi > v.M_s * G * v.h_s
    assert v.roll_coefficients().roll_gain == pytest.approx(v.M_s * v.h_s / v.k_phi)


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"M_s": -1.0}, "M_s"),
        ({"M_u": 0.0}, "M_u"),
        ({"a": -2.0, "b": 1.0}, "a \\+ b"),
        ({"k_phi": 5000.0}, "k_phi .* must exceed M_s g h_s"),
        ({"I_x": float("nan")}, "I_x"),
    ],
)
def test_invalid_parameters_name_the_key(changes, message):
    with pytest.raises(ConfigError, match=message):
        VehicleParams(**changes)


def test_toml_round_trip(tmp_path):
    v = VehicleParams(
        name='calibrated "van"',
        driven_axle=DrivenAxle.FRONT,
        roll=RollCoefficients(d_r1=2.5, c_r1=12.0, c_r2=250.0),
    )
    path = tmp_path / "vehicle.toml"
    path.write_text(vehicle_to_toml(v))
    assert load_vehicle(path) == v


def test_load_errors_name_the_file_and_key(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[vehicle]\nk_phi = 10.0\n")
    with pytest.raises(ConfigError, match=f"{path}.*k_phi"):
        load_vehicle(path)
    path.write_text("[vehicle]\nroll_stiffness = 1.0\n")
    with pytest.raises(ConfigError, match=r"unknown key.*roll_stiffness"):
        load_vehicle(path)
    path.write_text('[vehicle]\ndriven_axle = "middle"\n')
    with pytest.raises(ConfigError, match=r"driven_axle.*rear"):
        load_vehicle(path)
    path.write_text("[vehicle\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_vehicle(path)
