"""Vehicle parameters in the paper's symbols (Ryu, Moshchuk and Chen, ACC 2007), SI units.

The default is an SUV-like van: the VW Vanagon of CommonRoad's vehicle-model parameter
set 3 (`vehiclemodels.parameters_vehicle3`, commonroad-vehicle-models 3.0.2, TU Munich),
which is also the reference simulator's default plant, derived from its data sheet by
`rollcan.spec_sheet.vehicle_from_spec` (a test keeps the two equal):

    M_s, M_u   sprung mass 1316.6 kg; unsprung mass 2 x 81.1 kg (m_uf, m_ur, per axle)
    I_x        479.9 kg m^2 (I_Phi_s, sprung mass about its CG)
    I_z        2473.1 kg m^2; I_xz 0 (I_xz_s)
    a, b       1.151 m, 1.321 m
    h_s        0.804 m (h_s; CommonRoad's roll axis is at ground level, h_raf = h_rar = 0)
    k_phi      103 475 N m/rad: per axle the springs and anti-roll bar (K_s T^2 / 2 - K_ts,
               CommonRoad's auxiliary torsion stiffness being negative in its sign
               convention) in series with the tyres' vertical stiffness (K_zt T^2 / 2)
    c_phi      4 038 N m s/rad: the dampers (K_sd T^2 / 2) seen through the tyre spring
    C_f, C_r   169 965, 148 050 N/rad per axle = |p_ky1| times the static axle load
    track      1.559 m (mean of T_f, T_r); wheel radius 0.344 m (R_w)
    steering ratio 16 (typical for a van; CommonRoad has no handwheel)

A data sheet cannot know how a real body, its bushings and tyres add up: `roll`
(d_r1, c_r1, c_r2) can be set from `rollcan calibrate`, and then overrides the physical
derivation of the 1-DOF coefficients.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import asdict, dataclass, field, fields, replace
from enum import StrEnum
from pathlib import Path
from typing import Any

G = 9.81
"""Gravitational acceleration, m/s^2."""


class DrivenAxle(StrEnum):
    """Which axle is driven; eq. (8) takes v_x from the un-driven wheels."""

    REAR = "rear"
    FRONT = "front"
    ALL = "all"


class ConfigError(ValueError):
    """A configuration value is missing or outside its allowed range.

    The message names the file (when known), the key and the allowed range.
    """


def check_keys(data: dict[str, Any], table: type[Any], source: str) -> None:
    """ConfigError naming `source` and the keys of `data` that are no field of the
    dataclass `table`, with the known ones."""
    known = {f.name for f in fields(table)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ConfigError(f"{source}: unknown key(s) {', '.join(unknown)}; known: {sorted(known)}")


@dataclass(frozen=True, slots=True)
class RollCoefficients:
    """Coefficients of the 1-DOF roll model, eq. (6): phi'' + c_r1 phi' + c_r2 phi = d_r1 a_y,m.

    d_r1 in rad/(m s^2) per s^2 (M_s h_s / I_eq), c_r1 in 1/s (c_phi / I_eq),
    c_r2 in 1/s^2 (k_phi / I_eq).
    """

    d_r1: float
    c_r1: float
    c_r2: float

    @property
    def roll_gain(self) -> float:
        """Steady-state roll per unit measured lateral acceleration, rad/(m/s^2)."""
        return self.d_r1 / self.c_r2

    def roll_accel(self, ay_m: float, phi: float, p: float) -> float:
        """phi'' rad/s^2 by eq. (5) at a_y,m m/s^2, phi rad and p rad/s."""
        return self.d_r1 * ay_m - self.c_r2 * phi - self.c_r1 * p


@dataclass(frozen=True, slots=True)
class VehicleParams:
    """Parameters of the 3-DOF yaw-roll and 1-DOF roll models, SI units (see module docs)."""

    name: str = "CommonRoad vehicle 3 (VW Vanagon), from its data sheet"
    M_s: float = 1316.6  # kg
    M_u: float = 162.3  # kg, both axles' unsprung masses
    I_x: float = 479.9  # kg m^2, sprung mass roll inertia about its CG
    I_z: float = 2473.1  # kg m^2
    I_xz: float = 0.0  # kg m^2
    a: float = 1.151  # m, CG to front axle
    b: float = 1.321  # m, CG to rear axle
    h_s: float = 0.804  # m, sprung CG above the roll axis
    k_phi: float = 103475.0  # N m/rad, suspension and tyres in series
    c_phi: float = 4038.0  # N m s/rad
    C_f: float = 169965.0  # N/rad, front axle
    C_r: float = 148050.0  # N/rad, rear axle
    eps_f: float = 0.0  # rad/rad, front roll steer
    eps_r: float = 0.0  # rad/rad, rear roll steer
    track: float = 1.559  # m
    cg_height: float = 0.748  # m, whole-vehicle CG above ground (for the rollover index)
    steering_ratio: float = 16.0  # handwheel angle / road-wheel angle
    driven_axle: DrivenAxle = DrivenAxle.REAR
    wheel_radius: float = 0.344  # m
    roll: RollCoefficients | None = field(default=None)
    """Calibrated 1-DOF coefficients; None derives them from the physical parameters."""

    def __post_init__(self) -> None:
        validate(self)

    @property
    def mass(self) -> float:
        """Total mass, kg."""
        return self.M_s + self.M_u

    @property
    def wheelbase(self) -> float:
        """a + b, m."""
        return self.a + self.b

    @property
    def I_eq(self) -> float:
        """Roll inertia about the roll axis, I_x + M_s h_s^2, kg m^2 (the paper's choice)."""
        return self.I_x + self.M_s * self.h_s**2

    def roll_coefficients(self) -> RollCoefficients:
        """The 1-DOF coefficients: calibrated if given, else from the physical parameters.

        With the accelerometer on the sprung mass at its CG (docs/paper.md), the exact inertia is
        I_x alone, not I_x + M_s h_s^2: a_y,m already contains the -h_s dp/dt term.
        """
        if self.roll is not None:
            return self.roll
        return RollCoefficients(
            d_r1=self.M_s * self.h_s / self.I_x,
            c_r1=self.c_phi / self.I_x,
            c_r2=self.k_phi / self.I_x,
        )

    def understeer_gradient(self) -> float:
        """K_us = m (b C_r - a C_f) / (L C_f C_r), rad/(m/s^2) (linear bicycle model)."""
        return (
            self.mass
            * (self.b * self.C_r - self.a * self.C_f)
            / (self.wheelbase * self.C_f * self.C_r)
        )

    def with_roll(self, roll: RollCoefficients) -> VehicleParams:
        """A copy with calibrated 1-DOF coefficients."""
        return replace(self, roll=roll)


_POSITIVE = (
    "M_s",
    "M_u",
    "I_x",
    "I_z",
    "h_s",
    "k_phi",
    "c_phi",
    "C_f",
    "C_r",
    "track",
    "cg_height",
    "steering_ratio",
    "wheel_radius",
)


def _is_number(value: object) -> bool:
    """A finite int or float, not a bool (TOML's true would pass as 1)."""
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def validate(v: VehicleParams) -> None:
    """Raise ConfigError naming the key and the allowed range if `v` is not physical."""
    if not isinstance(v.name, str):
        raise ConfigError(f"name = {v.name!r}: must be a string")
    for key in _POSITIVE:
        value = getattr(v, key)
        if not (_is_number(value) and value > 0):
            raise ConfigError(f"{key} = {value!r}: must be a finite number > 0")
    for key in ("a", "b", "I_xz", "eps_f", "eps_r"):
        value = getattr(v, key)
        if not _is_number(value):
            raise ConfigError(f"{key} = {value!r}: must be a finite number")
    if v.a + v.b <= 0:
        raise ConfigError(f"a + b = {v.a + v.b}: must be > 0")
    min_k = v.M_s * G * v.h_s
    if v.k_phi <= min_k:
        raise ConfigError(
            f"k_phi = {v.k_phi} N m/rad: must exceed M_s g h_s = {min_k:.0f} N m/rad, "
            "or the roll model is unstable"
        )
    if v.roll is not None:
        for key in ("d_r1", "c_r1", "c_r2"):
            value = getattr(v.roll, key)
            if not (_is_number(value) and value > 0):
                raise ConfigError(f"roll.{key} = {value!r}: must be a finite number > 0")
        # As k_phi > M_s g h_s above: gravity's roll moment must not cancel the stiffness,
        # or the steady-state roll per a_y (the rollover index's scale) is infinite.
        if v.roll.d_r1 * G >= v.roll.c_r2:
            raise ConfigError(
                f"roll.c_r2 = {v.roll.c_r2!r}: must exceed roll.d_r1 * g = "
                f"{v.roll.d_r1 * G:.6g}, or the roll model is unstable"
            )


def vehicle_from_dict(data: dict[str, Any], source: str = "vehicle") -> VehicleParams:
    """Build parameters from a TOML table; unknown keys are an error, missing keys default."""
    check_keys(data, VehicleParams, source)
    kwargs = dict(data)
    if "driven_axle" in kwargs:
        try:
            kwargs["driven_axle"] = DrivenAxle(kwargs["driven_axle"])
        except ValueError:
            allowed = [a.value for a in DrivenAxle]
            raise ConfigError(
                f"{source}: driven_axle = {data['driven_axle']!r}: must be one of {allowed}"
            ) from None
    if "roll" in kwargs:
        roll = kwargs["roll"]
        if not isinstance(roll, dict) or set(roll) != {"d_r1", "c_r1", "c_r2"}:
            raise ConfigError(f"{source}: [roll] must hold exactly d_r1, c_r1, c_r2")
        for key, value in roll.items():
            if not (_is_number(value) and value > 0):
                raise ConfigError(f"{source}: roll.{key} = {value!r}: must be a finite number > 0")
        kwargs["roll"] = RollCoefficients(**{k: float(v) for k, v in roll.items()})
    try:
        return VehicleParams(**kwargs)
    except (ConfigError, TypeError) as exc:
        raise ConfigError(f"{source}: {exc}") from None


def read_toml(path: Path) -> dict[str, Any]:
    """A TOML file's table; ConfigError naming the file if it cannot be read or parsed."""
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise ConfigError(f"{path}: is a directory, not a file") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc.strerror or exc}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise ConfigError(
            f"{path}: line {line}: not UTF-8 text (byte {exc.start}: {raw[exc.start]:#04x}); "
            "TOML files are UTF-8"
        ) from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None


def load_vehicle(path: str | Path) -> VehicleParams:
    """Load a vehicle TOML file (as `rollcan calibrate` writes it; keys are the field names)."""
    path = Path(path)
    data = read_toml(path)
    table = data.get("vehicle", data)
    if not isinstance(table, dict):
        raise ConfigError(f"{path}: vehicle = {table!r}: must be a table of vehicle parameters")
    return vehicle_from_dict(table, source=str(path))


def vehicle_to_toml(v: VehicleParams) -> str:
    """Serialise parameters to TOML that `load_vehicle` reads back to an equal object."""
    lines = ["[vehicle]"]
    data = asdict(v)
    roll = data.pop("roll")
    for key, value in data.items():
        if isinstance(value, DrivenAxle):
            value = value.value
        lines.append(f"{key} = {toml_value(value)}")
    if roll is not None:
        lines.append("")
        lines.append("[vehicle.roll]")
        lines.extend(f"{key} = {toml_value(value)}" for key, value in roll.items())
    return "\n".join(lines) + "\n"


def toml_value(value: object) -> str:
    """A TOML literal for a string or a number (numbers as floats, full precision)."""
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    return repr(float(value)) if isinstance(value, int | float) else str(value)
