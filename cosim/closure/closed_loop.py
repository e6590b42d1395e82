"""The closed-loop stage of ``cosim identify --closed-loop SCENARIO``: the loop actually closed.

SCENARIO is flown as it is (its plant carries the effect: the true effect switched on in its ``[effects]``, or a
true vehicle of its own, ``plant_vehicle``), in lockstep with the in-process fleet
(:func:`cosim.master.closed_loop.fly`), under the nominal NMPC (``controllers.nmpc``, the scenario's own NMPC
params kept) predicting with

- the declared model (no ``model_file``, or the declared environment's own ``[[effects]]`` where it has some),
- the identified model (``params.model_file`` = identify's ``model.toml``),
- where the truth is known, the true model: the scenario's deterministic effect sections (and the plant
  vehicle's corrections of the declared one) written as a model file; it is "known" when
  :func:`cosim.config.model_file.model_effects` (and ``augmented_vehicle``) give them back exactly.

Tracking error per axis (median, RMS, max |e|, mm, after a settling time) comes from
:func:`cosim.master.summary.tracking_error`.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

from cosim.physics import registry

if TYPE_CHECKING:
    from cosim.config.environment import DeclaredEffect, Environment
    from cosim.config.model_file import AugmentedModel, VehicleCorrections
    from cosim.config.vehicle import Vehicle
    from cosim.scenario.schema import Scenario

#: The NMPC every variant flies (the nominal one: only its prediction model differs between variants).
NMPC_MODULE = "controllers.nmpc"
#: Settling time left out of the tracking figures, s.
SETTLE_S = 1.0
_MODEL_SECTIONS = tuple(e.name for e in registry.deterministic())


def _section_effects(name: str, sec: dict[str, Any], n_rotors: int) -> list[DeclaredEffect] | None:
    """A scenario effect section as model-file ``[[effects]]`` entries (None: no such entry exists). The plant has
    one parameter set for all walls, so a per-wall kind gets one entry, about the first wall."""
    from cosim.config.environment import DeclaredEffect

    e = registry.effect(name)
    if not e.candidates:
        return None
    c = e.candidates[0]
    return [DeclaredEffect(name=c.name, rotor=rotor, surface=c.surface_label(), params=params)
            for rotor, params in registry.section_entries(e, c, sec, n_rotors)]


def _vehicle_truth(plant: Vehicle, vehicle: Vehicle) -> tuple[VehicleCorrections | None, str]:
    """The plant vehicle as corrections of the declared ``vehicle`` (mass, inertia diagonal, rotor lag), or None
    and why the plant differs in a way no model file can say."""
    import numpy as np

    from cosim.config.environment import Environment
    from cosim.config.model_file import FORMAT, AugmentedModel, VehicleCorrections, augmented_vehicle, vehicle_value

    fields = {c.vehicle_field for c in registry.corrections()}
    found = {f: vehicle_value(plant, f) for f in sorted(fields)
             if not np.allclose(vehicle_value(plant, f), vehicle_value(vehicle, f), rtol=0.0, atol=0.0)}
    corrections = VehicleCorrections.model_validate(
        {f: float(v[0]) if len(v) == 1 else [float(x) for x in v] for f, v in found.items()})
    back = augmented_vehicle(AugmentedModel(format=FORMAT, vehicle=corrections,
                                            environment=Environment()), vehicle)
    if back.model_dump(exclude={"name"}) != plant.model_dump(exclude={"name"}):
        return None, "the plant vehicle differs from the declared one beyond mass, inertia diagonal and rotor lag"
    return corrections, ""


def true_model(scenario: Scenario, vehicle: Vehicle) -> tuple[AugmentedModel | None, str]:
    """The scenario's deterministic effects (and its plant vehicle's corrections of ``vehicle``) as a model file,
    or None and why it cannot be one."""
    from cosim.config.environment import Environment, load_environment
    from cosim.config.model_file import FORMAT, AugmentedModel, model_effects

    corrections, why = _vehicle_truth(scenario.plant_vehicle_model, vehicle)
    if corrections is None:
        return None, why

    truth = {name: getattr(scenario.effects, name).model_dump() for name in _MODEL_SECTIONS
             if getattr(scenario.effects, name).enabled}
    entries: list[Any] = []
    for name, sec in truth.items():
        found = _section_effects(name, sec, vehicle.n_rotors)
        if found is None:
            return None, f"the scenario's {name} section has no model-file form"
        entries += found
    env = load_environment(scenario.environment_path)
    model = AugmentedModel(format=FORMAT, vehicle=corrections, environment=Environment.model_validate(
        {**env.model_dump(), "effects": [e.model_dump() for e in entries]}))
    back = {k: v for k, v in model_effects(model, vehicle).model_dump().items() if k in truth}
    if back != truth:
        return None, "the scenario's effects do not map back onto themselves from a model file"
    return model, ""


def _variant(scenario: Scenario, name: str, model_file: Path | None) -> Scenario:
    """The scenario flown by the nominal NMPC alone, predicting with ``model_file`` (None: the bare model)."""
    from cosim.scenario.loading import scenario_from_dict

    data = scenario.model_dump(mode="json")
    nmpc = next((c for c in data["controllers"] if c["module"] == NMPC_MODULE), None)
    params = dict(nmpc["params"]) if nmpc is not None else {}
    params.pop("model_file", None)
    if model_file is not None:
        params["model_file"] = str(model_file.resolve())
    data["controllers"] = [{"name": "nmpc", "module": NMPC_MODULE, "active": True, "params": params}]
    data["vehicle"] = str(scenario.vehicle_path)
    data["environment"] = str(scenario.environment_path)
    if scenario.plant_vehicle_path is not None:
        data["plant_vehicle"] = str(scenario.plant_vehicle_path)
    data["name"] = f"{scenario.name}-{name}"
    path = scenario.path or Path("scenario.toml")
    return scenario_from_dict(data, base_dir=path.parent, path=path)


def fly_closed_loop(scenario_path: Path | Scenario, vehicle: Vehicle, env: Environment, model_file: Path, out: Path,
                    residual: dict[str, dict[str, float]] | None = None) -> dict[str, Any]:
    """Fly ``scenario_path`` (a file, or a loaded scenario) under the NMPC with the declared, the identified and
    (where known) the true model; ``residual`` ({"before": …, "after": …}, held-out residual RMS) is reported
    beside the tracking figures."""
    from cosim.config.model_file import FORMAT, AugmentedModel, write_model_file
    from cosim.master.closed_loop import fly
    from cosim.scenario.loading import load_scenario
    from cosim.scenario.schema import Scenario

    scenario = scenario_path if isinstance(scenario_path, Scenario) else load_scenario(scenario_path)
    runs_dir = out / "closed_loop"
    runs_dir.mkdir(parents=True, exist_ok=True)
    declared = None
    if env.effects:  # the declared model is the vehicle and the environment's own declared effects
        declared = write_model_file(AugmentedModel(format=FORMAT, environment=env), runs_dir / "declared_model.toml")
    models: dict[str, Path | None] = {"declared": declared, "identified": model_file}
    truth, why = true_model(scenario, vehicle)
    if truth is not None:
        models["true"] = write_model_file(truth, runs_dir / "true_model.toml")
    result: dict[str, Any] = {"scenario": str(scenario.path), "controller": NMPC_MODULE, "settle_s": SETTLE_S,
                              "residual": residual or {}, "true_model": why or "scenario effects"}
    for name, path in models.items():
        flight = fly(_variant(scenario, name, path), runs_dir, run_id=name)
        result[name] = {"run": str(flight.run_dir), "model_file": str(path) if path else None,
                        "status": flight.manifest.get("status"),
                        "tracking_mm": {a: {k: round(v, 3) for k, v in s.items() if k != "iqr_mm"}
                                        for a, s in flight.tracking_error(SETTLE_S).items()}}
    result["rms_reduction"] = {a: _reduction(result, a, "identified") for a in "xyz"}
    if "true" in result:
        result["bound_reduction"] = {a: _reduction(result, a, "true") for a in "xyz"}
    return result


def _reduction(result: dict[str, Any], axis: str, name: str) -> float | None:
    before = result["declared"]["tracking_mm"][axis]["rms_mm"]
    return round(1.0 - result[name]["tracking_mm"][axis]["rms_mm"] / before, 4) if before > 0 else None
