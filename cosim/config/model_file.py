"""The augmented model file: the declared model plus what identification found, loadable by the plant and NMPC.

Format (TOML, ``format = "cosim-augmented-model/1"``)::

    format = "cosim-augmented-model/1"
    source_log = "runs/…/ticks.parquet"          # provenance (informational)
    vehicle_file = "scenarios/vehicles/fiberthex.toml"
    environment_file = "scenarios/environments/ceiling.toml"

    [vehicle]                                    # corrections of the declared vehicle (only what was identified)
    mass = 2.70                                  # the vehicle field each correction candidate
    inertia = [0.04, 0.0422, 0.0827]             # names (Candidate.vehicle_field); the inertia's
    rotor_time_constant = 0.045                  # diagonal

    [environment]                                # an environment file (cosim.config.environment.Environment):
    floor = { z = 0.0 }                          # the declared geometry, the declared [[effects]] and the
    ceiling = { z = 2.2 }                        # identified ones (an identified effect replaces a declared one
    [[environment.effects]]                      # of the same name, rotor and surface)
    name = "ground"
    surface = "floor"
    params = { body_coefficient = 2.98, z_min_ratio = 0.5 }

    [identification]                             # the identification result (DESIGN.md §3), for the record
    …

:func:`load_model_file` reads it back; :func:`augmented_vehicle`, :func:`model_effects` and
:func:`augmented_plant_parameters` turn it into what the plant FMU (and the master, via a scenario's
``[effects]``) takes. Force and torque biases become per-rotor ``force_offset`` values (least squares through G);
what G cannot make (e.g. a lateral force on a quadrotor) is returned by :func:`unrepresented_wrench`, for the
FMU's external-wrench input. The plant has one wall-effect parameter set for all walls: the first wall entry
(the one that explained most) is used.

The format sits in config, below everything that reads or writes it: identify writes it
(:mod:`cosim.identify.augment` builds it from an identification), closure writes declared and true models,
controllers and the master's preflight read it.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict

from cosim.config.effects import Effects
from cosim.config.environment import Environment
from cosim.config.errors import ConfigError
from cosim.config.fmu_parameters import Value, plant_parameters
from cosim.config.loading import FiniteFloat, Vec3, load_toml
from cosim.config.vehicle import Vehicle
from cosim.physics import registry

FORMAT: Literal["cosim-augmented-model/1"] = "cosim-augmented-model/1"
#: Candidates that correct the vehicle (the model file's ``[vehicle]``), not an ``[[environment.effects]]`` entry.
VEHICLE_EFFECTS = tuple(c.name for c in registry.corrections())


class VehicleCorrections(BaseModel):
    """Identified corrections of the declared vehicle (None: keep the declared value)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    mass: FiniteFloat | None = None
    inertia: Vec3 | None = None
    rotor_time_constant: FiniteFloat | None = None


class AugmentedModel(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    format: Literal["cosim-augmented-model/1"]
    source_log: str = ""
    vehicle_file: str = ""
    environment_file: str = ""
    vehicle: VehicleCorrections = VehicleCorrections()
    environment: Environment
    identification: dict[str, Any] | None = None


def load_model_file(path: str | Path) -> AugmentedModel:
    """Load and validate an augmented model file (ConfigError naming the file and field on any problem)."""
    return load_toml(path, AugmentedModel)


def vehicle_value(vehicle: Vehicle, field_name: str) -> np.ndarray:
    """A vehicle field as a vector (a matrix: its diagonal), what a vehicle correction replaces."""
    value = np.asarray(getattr(vehicle, field_name), dtype=float)
    return np.diag(value) if value.ndim == 2 else np.atleast_1d(value)


def vehicle_correction(name: str, params: dict[str, float], current: np.ndarray) -> tuple[str, Any] | None:
    """(vehicle field, value) a vehicle-correction entry sets, None if it sets nothing (or is no correction): one
    parameter replaces the field, several its diagonal components (the missing ones keep ``current``)."""
    c = registry.candidate(name)[1]
    if not c.vehicle_field:
        return None
    if len(c.params) == 1:
        return (c.vehicle_field, params[c.params[0]]) if c.params[0] in params else None
    return c.vehicle_field, tuple(params.get(k, current[i]) for i, k in enumerate(c.params))


def augmented_vehicle(model: AugmentedModel, vehicle: Vehicle) -> Vehicle:
    """The declared vehicle with the model's corrections (and vehicle-level effects it declares) applied."""
    current = {c.vehicle_field: vehicle_value(vehicle, c.vehicle_field) for c in registry.corrections()}
    changed: set[str] = set()
    for e in model.environment.effects:  # vehicle effects declared in the environment's list (hand-written files)
        field = registry.candidate(e.name)[1].vehicle_field
        found = vehicle_correction(e.name, e.params, current.get(field, np.zeros(0)))
        if found is not None:
            current[found[0]] = np.atleast_1d(np.asarray(found[1], dtype=float))
            changed.add(found[0])
    for field, value in model.vehicle.model_dump().items():
        if value is not None:
            current[field] = np.atleast_1d(np.asarray(value, dtype=float))
            changed.add(field)
    update: dict[str, Any] = {}
    for field in sorted(changed):
        own = np.asarray(getattr(vehicle, field), dtype=float)
        if own.ndim < 2:
            update[field] = float(current[field][0])
            continue
        matrix = own.copy()  # a matrix field (the inertia): its diagonal is corrected
        matrix[np.diag_indices(len(matrix))] = current[field]
        if not np.allclose(matrix, own):
            update[field] = tuple(tuple(float(x) for x in row) for row in matrix)
    return Vehicle.model_validate({**vehicle.model_dump(), **update}) if update else vehicle


def _bias_wrench(model: AugmentedModel) -> np.ndarray:
    w = np.zeros(6)
    for e in model.environment.effects:
        c = registry.candidate(e.name)[1]
        if c.bias is not None:
            rows = slice(0, 3) if c.bias == "force" else slice(3, 6)
            w[rows] += [e.params.get(k, 0.0) for k in c.params]
    return w


def model_effects(model: AugmentedModel, vehicle: Vehicle) -> Effects:
    """The plant's effect settings (cosim.config.effects.Effects) for the model's effects."""
    sections: dict[str, dict[str, Any]] = {}
    for d in model.environment.effects:
        e, c = registry.candidate(d.name)
        if e.config:
            registry.fold_entry(e, c, sections, d.params, d.rotor, vehicle.n_rotors)
    bias = _bias_wrench(model)
    if np.any(bias != 0.0):
        carrier = registry.bias_carrier()
        offsets = np.linalg.pinv(vehicle.allocation_matrix) @ bias
        key = carrier.params[0].key
        own = sections.get(carrier.name, {}).get(key, [0.0] * len(offsets))  # identified offsets: biases add
        sections[carrier.name] = {"enabled": True, key: [float(a + b) for a, b in zip(own, offsets)]}
    try:
        return Effects.model_validate(sections)
    except Exception as exc:
        raise ConfigError(f"cannot be mapped to plant effect settings ({str(exc).splitlines()[0]})",
                          field="environment.effects") from None


def unrepresented_wrench(model: AugmentedModel, vehicle: Vehicle) -> np.ndarray:
    """The part of the model's constant force/torque biases that per-rotor force offsets cannot produce."""
    bias = _bias_wrench(model)
    G = vehicle.allocation_matrix
    return bias - G @ (np.linalg.pinv(G) @ bias)


def augmented_plant_parameters(model: AugmentedModel, vehicle: Vehicle, **kwargs: Any) -> dict[str, Value]:
    """Every plant FMU parameter for flying the augmented model (``kwargs`` as for ``plant_parameters``)."""
    return plant_parameters(augmented_vehicle(model, vehicle), model.environment, model_effects(model, vehicle),
                            **kwargs)


# --- writing -------------------------------------------------------------------------------------------------


def vehicle_toml(vehicle: Vehicle) -> str:
    """A vehicle file (DESIGN.md §3) for ``vehicle``."""
    lines = [f"name = {_toml_value(vehicle.name)}", f"mass = {_toml_value(float(vehicle.mass))}",
             f"inertia = {_toml_value([[float(x) for x in row] for row in vehicle.inertia])}",
             f"rotor_radius = {_toml_value(float(vehicle.rotor_radius))}",
             f"torque_coefficient = {_toml_value(float(vehicle.torque_coefficient))}",
             f"rotor_time_constant = {_toml_value(float(vehicle.rotor_time_constant))}",
             f"force_limits = {_toml_value([float(x) for x in vehicle.force_limits])}"]
    for r in vehicle.rotors:
        lines += ["", "[[rotors]]", f"position = {_toml_value([float(x) for x in r.position])}",
                  f"axis = {_toml_value([float(x) for x in r.axis])}", f"spin = {r.spin}"]
    return "\n".join(lines) + "\n"


def unflown(model: AugmentedModel) -> list[str]:
    """The model's effects no plant effect, vehicle field or bias carries (identify-only terms): the plant files
    leave them out, and say so."""
    out = []
    for d in model.environment.effects:
        e, c = registry.candidate(d.name)
        if not (e.config or c.vehicle_field or c.bias):
            out.append(d.name)
    return list(dict.fromkeys(out))


def write_plant_files(model: AugmentedModel, vehicle: Vehicle, out_dir: Path) -> dict[str, Path]:
    """What a scenario needs to fly the augmented plant: ``augmented_vehicle.toml`` (the corrected vehicle, for
    ``vehicle = ...``) and ``scenario_effects.toml`` (an ``[effects]`` table to paste into a scenario)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    veh = out_dir / "augmented_vehicle.toml"
    veh.write_text("# The declared vehicle with the identified corrections (cosim identify).\n"
                   + vehicle_toml(augmented_vehicle(model, vehicle)))
    effects = model_effects(model, vehicle)
    rest = [round(float(x), 6) for x in unrepresented_wrench(model, vehicle)]
    lines = ["# The identified plant effects as a scenario [effects] table (cosim identify); the scenario's own",
             "# turbulence and noise sections are not part of the model. Constant wrench the rotors cannot make",
             f"# (external-wrench input, body frame): {rest}"]
    missing = unflown(model)
    if missing:
        lines.append(f"# Identified but not simulated by the plant (model.toml records them): {', '.join(missing)}")
    lines.append("[effects]")
    for name in Effects.model_fields:
        section = getattr(effects, name)
        if section.enabled:
            lines.append(f"{name} = {_toml_value(section.model_dump())}")
    fx = out_dir / "scenario_effects.toml"
    fx.write_text("\n".join(lines) + "\n")
    return {"vehicle": veh, "scenario_effects": fx}


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError("non-finite value")
        return repr(float(v))
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        items = [f"{_key(k)} = {_toml_value(x)}" for k, x in v.items() if x is not None]
        return "{ " + ", ".join(items) + " }" if items else "{}"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def _key(k: str) -> str:
    return k if k.replace("_", "").replace("-", "").isalnum() else json.dumps(k)


def write_model_file(model: AugmentedModel, path: str | Path) -> Path:
    """Write ``model`` as TOML (what :func:`load_model_file` reads)."""
    env = model.environment
    lines = ["# Augmented model written by `cosim identify` (cosim.config.model_file documents the format).",
             f"format = {_toml_value(model.format)}", f"source_log = {_toml_value(model.source_log)}",
             f"vehicle_file = {_toml_value(model.vehicle_file)}",
             f"environment_file = {_toml_value(model.environment_file)}", "", "[vehicle]"]
    for k, v in model.vehicle.model_dump().items():
        if v is not None:
            lines.append(f"{k} = {_toml_value(v)}")
    lines += ["", "[environment]", f"floor = {_toml_value(env.floor.model_dump())}"]
    if env.ceiling is not None:
        lines.append(f"ceiling = {_toml_value(env.ceiling.model_dump())}")
    if env.walls:
        lines.append(f"walls = {_toml_value([w.model_dump() for w in env.walls])}")
    for e in env.effects:
        lines += ["", "[[environment.effects]]", f"name = {_toml_value(e.name)}"]
        if e.rotor is not None:
            lines.append(f"rotor = {e.rotor}")
        if e.surface is not None:
            lines.append(f"surface = {_toml_value(e.surface)}")
        lines.append(f"params = {_toml_value(e.params)}")
    if model.identification is not None:
        ident = model.identification
        lines += ["", "[identification]"]
        for k, v in ident.items():
            if k != "effects":
                lines.append(f"{k} = {_toml_value(v)}")
        for e in ident.get("effects", []):
            lines += ["", "[[identification.effects]]"]
            lines += [f"{k} = {_toml_value(v)}" for k, v in e.items() if v is not None]
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines) + "\n")
    return out
