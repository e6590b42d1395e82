"""The closed-loop stage of ``cosim identify --closed-loop SCENARIO``: the scenario flown by the master."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from cosim.physics import registry

if TYPE_CHECKING:
    from cosim.config.environment import Environment
    from cosim.config.vehicle import Vehicle
    from cosim.identify.model_file import AugmentedModel


#: The deterministic effect sections, which the closed loop takes from the model (the effect registry's).
_MODEL_SECTIONS = tuple(e.name for e in registry.deterministic())


def fly_closed_loop(scenario_path: Path, vehicle: Vehicle, env: Environment, model: AugmentedModel, out: Path,
                    log_path: Path, map_file: str | Path | None = None) -> dict[str, Any]:
    """Fly ``scenario_path`` with the master twice: plant = declared model, plant = augmented model.

    Both keep the scenario's stochastic sections (turbulence, noise) and events; the deterministic effect
    sections come from the model. Reports each run's tracking error and, where the log has the same time base,
    its RMS position difference from the log (a replay: the augmented plant should reproduce the flight).
    """
    from cosim.identify.logs import read_log
    from cosim.identify.model_file import AugmentedModel, augmented_vehicle, model_effects, vehicle_toml
    from cosim.master.loop import Master, RunOptions
    from cosim.master.recorder import load_ticks
    from cosim.master.summary import tracking_error
    from cosim.scenario.schema import load_scenario, scenario_from_dict

    scenario = load_scenario(scenario_path)
    declared = AugmentedModel(format="cosim-augmented-model/1", environment=env)
    runs_dir = out / "closed_loop"
    runs_dir.mkdir(parents=True, exist_ok=True)
    logged = read_log(log_path, map_file)
    result: dict[str, Any] = {"scenario": str(scenario_path)}
    for name, m, v in (("declared", declared, vehicle), ("augmented", model, augmented_vehicle(model, vehicle))):
        vehicle_path = runs_dir / f"{name}_vehicle.toml"
        vehicle_path.write_text(vehicle_toml(v))
        effects = model_effects(m, v).model_dump()
        data = scenario.model_dump(mode="json")
        for section in _MODEL_SECTIONS:
            data["effects"][section] = effects[section]
        data["vehicle"] = str(vehicle_path.resolve())
        data["environment"] = str(scenario.environment_path)
        data["name"] = f"{scenario.name}-{name}"
        variant = scenario_from_dict(data, base_dir=scenario_path.parent, path=scenario_path)
        master = Master(variant, RunOptions(runs_dir=runs_dir, run_id=f"{name}"))
        master.run()
        ticks = load_ticks(master.run_dir)
        err = tracking_error(master.run_dir)
        entry: dict[str, Any] = {"run": str(master.run_dir),
                                 "tracking_rms_mm": [round(err[a]["rms_mm"], 2) for a in "xyz"]}
        t = ticks["t"].to_numpy()
        if len(t) > 1 and abs(float(np.median(np.diff(t))) - float(np.median(np.diff(logged.t)))) < 1e-9:
            p = ticks[["px", "py", "pz"]].to_numpy()
            q = np.column_stack([np.interp(t, logged.t, logged.p[:, j]) for j in range(3)])
            inside = (t >= logged.t[0]) & (t <= logged.t[-1])
            entry["rms_difference_from_log_mm"] = [round(1000 * float(np.sqrt(np.mean((p - q)[inside, j] ** 2))), 2)
                                                   for j in range(3)]
        result[name] = entry
    return result
