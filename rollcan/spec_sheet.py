"""A vehicle file from a vehicle's data sheet: the parameters a user can look up, turned
into the models' parameters by physics alone (no data, no fitting).

    spec = load_spec("my_van.spec.toml")
    vehicle = vehicle_from_spec(spec)          # rollcan.vehicle.VehicleParams

What the data sheet gives (SI units; per wheel where it says so):
- masses: total mass m, unsprung mass per axle m_u,f and m_u,r (both wheels);
- inertias of the sprung mass: roll I_x about its own CG, yaw I_z, product I_xz;
- geometry: CG to front / rear axle a, b; track per axle T_f, T_r; whole-vehicle CG height
  h_cg; sprung CG height above the roll axis h_s; wheel radius; steering ratio;
- suspension: spring rate and damper rate at the wheel, per wheel, front and rear; anti-roll
  bar rate per axle (N m/rad of body roll);
- tyres: vertical stiffness per tyre; cornering stiffness per unit normal load (1/rad).

The derivation (`vehicle_from_spec`):
- Suspension roll stiffness per axle: k_s = K_spring T^2 / 2 + k_bar (a wheel pair of
  rate K, T apart, resists a body roll phi with the moment K T^2 / 2 phi); damping
  likewise c_s = C_damper T^2 / 2.
- The tyres are a second roll spring in series: the body rolls on the suspension, and the
  axle rolls on its tyres, k_t = K_tyre T^2 / 2. The body's roll angle against the road is
  the sum of both, so the effective stiffness per axle is k_s k_t / (k_s + k_t). A stiff
  suspension on soft tyres rolls far more than its springs alone say (on the reference
  vehicles the tyres add 15-25 % to the roll gain).
- Damping through the series tyre spring, at the frequencies a body rolls (well below
  the tyres' own hop mode), acts as c_s (k_t / (k_s + k_t))^2.
- k_phi and c_phi sum both axles. The 1-DOF coefficients then follow in
  `VehicleParams.roll_coefficients` (d_r1 = M_s h_s / I_x, c_r1 = c_phi / I_x,
  c_r2 = k_phi / I_x).
- Axle cornering stiffness: the tyre's coefficient times the axle's static load, front
  m g b / L, rear m g a / L (linear in load, as the data sheet's coefficient means).
- M_s = m - m_u,f - m_u,r; track = the mean of the two axles' tracks.

What a data sheet cannot give is how the car's body, bushings and tyres really add up;
`rollcan calibrate` measures that from a drive and is the better vehicle file where a
drive with a roll-rate sensor is possible.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

from rollcan.vehicle import ConfigError, DrivenAxle, G, VehicleParams, check_keys, toml_value


@dataclass(frozen=True, slots=True)
class SpecSheet:
    """A vehicle's data-sheet parameters, SI units (module docs)."""

    name: str
    mass: float  # kg, whole vehicle
    unsprung_mass_front: float  # kg, front axle (both wheels)
    unsprung_mass_rear: float  # kg
    I_x: float  # kg m^2, sprung mass roll inertia about its CG
    I_z: float  # kg m^2, yaw inertia
    a: float  # m, CG to front axle
    b: float  # m, CG to rear axle
    track_front: float  # m
    track_rear: float  # m
    cg_height: float  # m, whole-vehicle CG above ground
    h_s: float  # m, sprung-mass CG above the roll axis
    spring_rate_front: float  # N/m at the wheel, per wheel
    spring_rate_rear: float  # N/m
    damper_rate_front: float  # N s/m at the wheel, per wheel
    damper_rate_rear: float  # N s/m
    anti_roll_front: float  # N m/rad of body roll, front bar (0: none)
    anti_roll_rear: float  # N m/rad
    tyre_vertical_stiffness: float  # N/m per tyre
    tyre_cornering_coefficient: float  # 1/rad: cornering stiffness per N of normal load
    wheel_radius: float  # m
    steering_ratio: float  # handwheel angle / road-wheel angle
    driven_axle: str = "rear"  # "rear", "front" or "all"
    I_xz: float = 0.0  # kg m^2

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in ("name", "driven_axle"):
                if not isinstance(value, str):
                    raise ConfigError(f"{f.name} = {value!r}: must be a string")
                continue
            if not (isinstance(value, int | float) and math.isfinite(value)):
                raise ConfigError(f"{f.name} = {value!r}: must be a finite number")
            if value < 0 or (value == 0 and f.name not in _MAY_BE_ZERO):
                raise ConfigError(f"{f.name} = {value!r}: must be > 0")
        if self.unsprung_mass_front + self.unsprung_mass_rear >= self.mass:
            raise ConfigError("unsprung masses must be less than the total mass")
        try:
            DrivenAxle(self.driven_axle)
        except ValueError:
            allowed = [d.value for d in DrivenAxle]
            raise ConfigError(f"driven_axle = {self.driven_axle!r}: one of {allowed}") from None


_MAY_BE_ZERO = {
    "anti_roll_front",
    "anti_roll_rear",
    "damper_rate_front",
    "damper_rate_rear",
    "I_xz",
}


def axle_roll_stiffness(spring: float, bar: float, tyre: float, track: float) -> float:
    """Effective roll stiffness of one axle, N m/rad: suspension and tyres in series."""
    suspension = spring * track**2 / 2.0 + bar
    tyres = tyre * track**2 / 2.0
    return suspension * tyres / (suspension + tyres)


def axle_roll_damping(spring: float, bar: float, damper: float, tyre: float, track: float) -> float:
    """Effective roll damping of one axle, N m s/rad, seen through the series tyre spring."""
    suspension = spring * track**2 / 2.0 + bar
    tyres = tyre * track**2 / 2.0
    return damper * track**2 / 2.0 * (tyres / (suspension + tyres)) ** 2


def vehicle_from_spec(spec: SpecSheet) -> VehicleParams:
    """The models' parameters from a data sheet (module docs give each formula)."""
    s = spec
    wheelbase = s.a + s.b
    k_phi = axle_roll_stiffness(
        s.spring_rate_front, s.anti_roll_front, s.tyre_vertical_stiffness, s.track_front
    ) + axle_roll_stiffness(
        s.spring_rate_rear, s.anti_roll_rear, s.tyre_vertical_stiffness, s.track_rear
    )
    c_phi = axle_roll_damping(
        s.spring_rate_front,
        s.anti_roll_front,
        s.damper_rate_front,
        s.tyre_vertical_stiffness,
        s.track_front,
    ) + axle_roll_damping(
        s.spring_rate_rear,
        s.anti_roll_rear,
        s.damper_rate_rear,
        s.tyre_vertical_stiffness,
        s.track_rear,
    )
    front_load = s.mass * G * s.b / wheelbase
    rear_load = s.mass * G * s.a / wheelbase
    return VehicleParams(
        name=f"{s.name}, from its data sheet",
        M_s=s.mass - s.unsprung_mass_front - s.unsprung_mass_rear,
        M_u=s.unsprung_mass_front + s.unsprung_mass_rear,
        I_x=s.I_x,
        I_z=s.I_z,
        I_xz=s.I_xz,
        a=s.a,
        b=s.b,
        h_s=s.h_s,
        k_phi=k_phi,
        c_phi=c_phi,
        C_f=s.tyre_cornering_coefficient * front_load,
        C_r=s.tyre_cornering_coefficient * rear_load,
        track=(s.track_front + s.track_rear) / 2.0,
        cg_height=s.cg_height,
        steering_ratio=s.steering_ratio,
        driven_axle=DrivenAxle(s.driven_axle),
        wheel_radius=s.wheel_radius,
    )


def spec_from_dict(data: dict[str, Any], source: str = "spec") -> SpecSheet:
    """A SpecSheet from a TOML table; unknown or missing keys are an error."""
    check_keys(data, SpecSheet, source)
    try:
        return SpecSheet(**data)
    except TypeError as exc:
        raise ConfigError(f"{source}: {exc}") from None
    except ConfigError as exc:
        raise ConfigError(f"{source}: {exc}") from None


def load_spec(path: str | Path) -> SpecSheet:
    """Load a data-sheet TOML file (a [spec] table, keys as the SpecSheet fields)."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    table = data.get("spec", data)
    if not isinstance(table, dict):
        raise ConfigError(f"{path}: [spec] must be a table")
    return spec_from_dict(table, str(path))


def spec_to_toml(spec: SpecSheet) -> str:
    """Serialise a spec sheet to TOML that `load_spec` reads back to an equal object."""
    lines = ["[spec]", *(f"{key} = {toml_value(value)}" for key, value in asdict(spec).items())]
    return "\n".join(lines) + "\n"
