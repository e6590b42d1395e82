"""How a vehicle file, an environment file and effect settings become the plant FMU's parameter values.

The only place that knows both the file formats (``cosim.config``) and the FMU's variable names
(``cosim.physics.params``). Shared configuration, not importer internals: the exporter (``cosim.fmu``) writes
its start values and SSP parameter sets from it, the importer (``cosim.plant``) configures a run with it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from cosim.config.effects import Effects
from cosim.config.environment import Environment
from cosim.config.vehicle import Vehicle, default_vehicle_path, load_vehicle
from cosim.physics import registry
from cosim.physics.params import MAX_ROTORS, PARAMS
from cosim.physics.plant import INITIAL_NAMES

Value = float | int | bool


DEFAULT_HOVER_POSITION = (0.0, 0.0, 1.0)  # m: the FMU's own start pose, 1 m over the default floor


def physics_baseline() -> dict[str, Value]:
    """Every settable parameter at the physics table's default (no vehicle): the base a run overlays.

    A run sets every parameter explicitly from this base, so the FMU's own start values (the flyable default
    vehicle) never leak into a run that configures another vehicle or environment.
    """
    out: dict[str, Value] = {}
    for spec in PARAMS:
        if spec.kind == "boolean":
            out[spec.name] = bool(spec.default)
        elif spec.kind == "real":
            out[spec.name] = float(spec.default)
    out |= {name: (1.0 if name == "initial.qw" else 0.0) for name in INITIAL_NAMES}
    return out | {"solver_step_max": 1.0e-3, "n_rotors": 6, "n_walls": 0, "seed": 0}


def _xyz(prefix: str, v: Sequence[float]) -> dict[str, Value]:
    return {f"{prefix}.{c}": float(x) for c, x in zip("xyz", v)}


def vehicle_parameters(vehicle: Vehicle) -> dict[str, Value]:
    J = vehicle.inertia_matrix
    out: dict[str, Value] = {
        "mass": vehicle.mass,
        "inertia.xx": J[0, 0], "inertia.yy": J[1, 1], "inertia.zz": J[2, 2],
        "inertia.xy": J[0, 1], "inertia.xz": J[0, 2], "inertia.yz": J[1, 2],
        "rotor_radius": vehicle.rotor_radius,
        "torque_coefficient": vehicle.torque_coefficient,
        "rotor_time_constant": vehicle.rotor_time_constant,
        "force_min": vehicle.force_limits[0],
        "force_max": vehicle.force_limits[1],
        "n_rotors": vehicle.n_rotors,
    }
    for i, rotor in enumerate(vehicle.rotors, start=1):
        out |= _xyz(f"rotor[{i}].position", rotor.position)
        out |= _xyz(f"rotor[{i}].axis", rotor.axis)
        out[f"rotor[{i}].spin"] = float(rotor.spin)
    return out


def environment_parameters(environment: Environment) -> dict[str, Value]:
    floor = environment.floor
    out: dict[str, Value] = {"floor.z": floor.z, "n_walls": len(environment.walls)}
    if floor.x is not None:
        out |= {"floor.x_min": floor.x[0], "floor.x_max": floor.x[1]}
    if floor.y is not None:
        out |= {"floor.y_min": floor.y[0], "floor.y_max": floor.y[1]}
    if environment.ceiling is not None:
        out["ceiling.z"] = environment.ceiling.z
    for j, wall in enumerate(environment.walls, start=1):
        out |= _xyz(f"wall[{j}].point", wall.point)
        out |= _xyz(f"wall[{j}].normal", wall.normal)
    return out


def effect_parameters(effects: Effects, n_rotors: int = MAX_ROTORS) -> dict[str, Value]:
    """Switches and parameters of every effect section, named as FMU variables (from the effect registry)."""
    out: dict[str, Value] = {}
    for e in registry.configurable():
        out |= registry.fmu_values(e, effects.section(e.name).model_dump(), n_rotors, MAX_ROTORS)
    return out


def initial_parameters(
    position: Sequence[float], yaw: float = 0.0, rotor_forces: Sequence[float] | None = None
) -> dict[str, Value]:
    """Initial pose of the declared origin (level, at rest, heading ``yaw``) and initial rotor forces."""
    out: dict[str, Value] = {f"initial.p{c}": float(x) for c, x in zip("xyz", position)}
    out |= {"initial.qw": math.cos(yaw / 2), "initial.qx": 0.0, "initial.qy": 0.0, "initial.qz": math.sin(yaw / 2)}
    for i, f in enumerate(rotor_forces or [], start=1):
        out[f"initial.gamma{i}"] = float(f)
    return out


def plant_parameters(
    vehicle: Vehicle, environment: Environment, effects: Effects | None = None,
    initial_position: Sequence[float] = (0.0, 0.0, 1.0), initial_yaw: float = 0.0, seed: int = 0,
    start_in_hover: bool = True,
) -> dict[str, Value]:
    """Every parameter the FMU needs for one run. ``start_in_hover`` starts the rotors at hover forces."""
    gammas = list(vehicle.hover_forces()) if start_in_hover else None
    return (
        physics_baseline()
        | vehicle_parameters(vehicle)
        | environment_parameters(environment)
        | effect_parameters(effects or Effects(), vehicle.n_rotors)
        | initial_parameters(initial_position, initial_yaw, gammas)
        | {"seed": seed}
    )


def flyable_defaults() -> dict[str, Value]:
    """The FMU's start values: the default vehicle in the default environment, every effect off, at rest
    1 m over the floor with its rotors at hover forces (a tool that sets nothing sees it hover)."""
    vehicle = load_vehicle(default_vehicle_path())
    return plant_parameters(vehicle, Environment(), Effects(), initial_position=DEFAULT_HOVER_POSITION)


def hover_commands() -> list[float]:
    """Start values of the rotor-force inputs ``f_cmd[1..8]``: the default vehicle's hover forces."""
    forces = list(load_vehicle(default_vehicle_path()).hover_forces())
    return [float(f) for f in forces] + [0.0] * (MAX_ROTORS - len(forces))
