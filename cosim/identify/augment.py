"""The augmented model of an identification (:mod:`cosim.config.model_file`'s format, built from what was found).

Identified effects join the declared environment's ``[[effects]]`` (replacing a declared one of the same name,
rotor and surface); vehicle-correction candidates become the model's ``[vehicle]`` corrections instead.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from cosim.config.environment import DeclaredEffect
from cosim.config.model_file import (
    FORMAT,
    VEHICLE_EFFECTS,
    AugmentedModel,
    VehicleCorrections,
    vehicle_correction,
    vehicle_value,
)
from cosim.identify.select import FittedEffect, Identification
from cosim.physics import registry


def _same(a: DeclaredEffect, name: str, rotor: int | None, surface: str | None) -> bool:
    return a.name == name and a.rotor == rotor and (a.surface is None or surface is None or a.surface == surface)


def _effect_entry(e: FittedEffect) -> DeclaredEffect:
    params = e.model_params if e.model_params is not None else {**e.candidate.fixed, **e.params}
    return DeclaredEffect(name=e.name, params=params, rotor=e.candidate.rotor, surface=e.candidate.surface)


def model_from_identification(ident: Identification, vehicle_file: str | Path, environment_file: str | Path,
                              source_log: str | Path) -> AugmentedModel:
    """The augmented model of an identification: declared environment + identified effects + vehicle fixes."""
    env = ident.residual.environment
    effects = list(env.effects)
    declared = {c.vehicle_field: vehicle_value(ident.residual.vehicle, c.vehicle_field)
                for c in registry.corrections()}
    corrections: dict[str, Any] = {}
    for name, params in [*((d.name, d.params) for d in env.effects), *((e.name, e.params) for e in ident.effects)]:
        found = vehicle_correction(name, params, declared.get(registry.candidate(name)[1].vehicle_field,
                                                              np.zeros(0)))
        if found is not None:
            corrections[found[0]] = found[1]
    for e in ident.effects:
        if e.name not in VEHICLE_EFFECTS:
            entry = _effect_entry(e)
            effects = [d for d in effects if not _same(d, entry.name, entry.rotor, entry.surface)] + [entry]
    effects = [d for d in effects if d.name not in VEHICLE_EFFECTS]
    return AugmentedModel(
        format=FORMAT, source_log=str(source_log), vehicle_file=str(vehicle_file),
        environment_file=str(environment_file), vehicle=VehicleCorrections(**corrections),
        environment=env.model_copy(update={"effects": effects}), identification=ident.to_json(),
    )
