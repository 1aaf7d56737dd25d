"""The data sheets of the simulator's vehicles: what a user of each car could look up.

CommonRoad's parameter sets are the cars' published data (masses, inertias, geometry,
spring, damper and tyre rates); `spec_sheet(n)` reads them into a `SpecSheet` with the
conversions a user makes from such a sheet, and nothing else. The shipped files
`rollcan/data/vehicles/<slug>.spec.toml` are these sheets (a test keeps them equal).
"""

from __future__ import annotations

from pathlib import Path

from rollcan.files import write_atomic
from rollcan.sim.plant import VEHICLE_NAMES, VEHICLES
from rollcan.spec_sheet import SpecSheet, spec_to_toml, vehicle_from_spec
from rollcan.vehicle import vehicle_to_toml

STEERING_RATIO = 16.0
"""CommonRoad has no handwheel; the sensor model and these sheets use 16 for every car."""

SLUGS = {1: "ford-escort", 2: "bmw-320i", 3: "vw-vanagon"}
"""File-name stem of each CommonRoad vehicle's shipped files."""


def spec_sheet(vehicle: int) -> SpecSheet:
    """The data sheet of CommonRoad parameter set `vehicle` (1, 2 or 3)."""
    p = VEHICLES[vehicle]()
    engine_front = p.T_se  # share of the engine torque at the front axle
    driven = "front" if engine_front >= 1.0 else "rear" if engine_front <= 0.0 else "all"
    return SpecSheet(
        name=f"CommonRoad vehicle {vehicle} ({VEHICLE_NAMES[vehicle]})",
        mass=p.m,
        unsprung_mass_front=p.m_uf,
        unsprung_mass_rear=p.m_ur,
        I_x=p.I_Phi_s,
        I_z=p.I_z,
        I_xz=p.I_xz_s,
        a=p.a,
        b=p.b,
        track_front=p.T_f,
        track_rear=p.T_r,
        cg_height=p.h_cg,
        # the roll axis is at ground level in CommonRoad (h_raf = h_rar = 0)
        h_s=p.h_s,
        spring_rate_front=p.K_sf,
        spring_rate_rear=p.K_sr,
        damper_rate_front=p.K_sdf,
        damper_rate_rear=p.K_sdr,
        # CommonRoad's auxiliary torsion stiffness is negative in its sign convention
        anti_roll_front=-p.K_tsf,
        anti_roll_rear=-p.K_tsr,
        tyre_vertical_stiffness=p.K_zt,
        # Pacejka's K_y = p_ky1 F_z: the cornering stiffness per N of load, 1/rad
        tyre_cornering_coefficient=abs(p.tire.p_ky1),
        wheel_radius=p.R_w,
        steering_ratio=STEERING_RATIO,
        driven_axle=driven,
    )


def write_vehicle_files(folder: Path) -> list[Path]:
    """Write each vehicle's `<slug>.spec.toml` (its data sheet) and `<slug>.toml` (the
    vehicle file derived from it) into `folder`; returns the paths."""
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    for vehicle, slug in SLUGS.items():
        spec = spec_sheet(vehicle)
        header = f"# {spec.name}: its data sheet (rollcan.sim.spec_sheets)\n"
        written.append(folder / f"{slug}.spec.toml")
        write_atomic(written[-1], header + spec_to_toml(spec))
        header = f"# {spec.name}: derived from {slug}.spec.toml by rollcan.spec_sheet\n"
        written.append(folder / f"{slug}.toml")
        write_atomic(written[-1], header + vehicle_to_toml(vehicle_from_spec(spec)))
    return written
