"""Build the plant a scenario runs on: an FMU (read from its model description and mapping) or the CasADi
reference; for a multirotor mapping the scenario's vehicle, environment and effects become its parameters."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from cosim.config.effects import Effects
from cosim.config.fmu_parameters import effect_parameters, plant_parameters
from cosim.plant.casadi_plant import CasadiPlant
from cosim.plant.fmi_plant import FmiPlant
from cosim.plant.mapping import ModelVariables, load_mapping, mapping_path
from cosim.plant.protocol import Plant
from cosim.scenario.schema import Scenario

#: Plant implementations by name (RunOptions.plant).
PLANTS = ("fmu", "casadi")


@dataclass
class PlantEffects:
    """The effects a multirotor plant was configured with; a scenario's set_effect changes only what differs."""

    effects: Effects | None
    n_rotors: int
    values: dict[str, float | int | bool] = field(default_factory=dict)

    def change(self, plant: Plant, effects: Effects) -> None:
        if self.effects is None:
            raise ValueError("this plant has no effect library (its mapping is not a multirotor's)")
        values = effect_parameters(effects, self.n_rotors)
        plant.configure({k: v for k, v in values.items() if self.values.get(k) != v})
        self.effects, self.values = effects, values


def build_plant(scenario: Scenario, fmu: Path, kind: str = "fmu") -> tuple[Plant, PlantEffects]:
    """The initialised plant at t = 0 and its effect state; it flies the scenario's ``plant_vehicle`` (its truth,
    default the declared vehicle)."""
    vehicle = scenario.plant_vehicle_model
    n = vehicle.n_rotors
    params = plant_parameters(vehicle, scenario.environment_model, scenario.effects,
                              initial_position=scenario.initial_position, initial_yaw=scenario.initial_yaw,
                              seed=scenario.seed)
    effects = PlantEffects(scenario.effects, n, effect_parameters(scenario.effects, n))
    if kind == "casadi":
        return CasadiPlant(params, n), effects
    variables = ModelVariables.read(fmu)
    mapping = load_mapping(mapping_path(fmu, variables.model_name), variables, n)
    plant = FmiPlant(fmu, variables, mapping)
    if mapping.kind == "multirotor":
        plant.configure(params)
    else:
        effects = PlantEffects(None, n)
    plant.initialize()
    return plant, effects
