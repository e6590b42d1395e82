"""Loading a scenario: read the TOML file (or take a dict), validate it, load the vehicle and environment it
names and check the scenario against them. The format is the docstring of :mod:`cosim.scenario.schema`."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, ValidationError

from cosim.config.environment import load_environment
from cosim.config.errors import ConfigError
from cosim.config.loading import load_toml
from cosim.config.vehicle import load_vehicle
from cosim.scenario.errors import condense
from cosim.scenario.room import check_against_files
from cosim.scenario.schema import Scenario

__all__ = ["load_scenario", "scenario_from_dict"]


class _Document(BaseModel):
    """Any TOML table: lets :func:`load_toml` do the reading and parsing, the scenario is validated after."""

    model_config = ConfigDict(extra="allow")


def _with_controller_files(data: Mapping[str, Any], base: Path) -> dict[str, Any]:
    """``data`` with each controller file (a ``module`` ending in .py) made absolute, relative to ``base``."""
    out = dict(data)
    if isinstance(out.get("controllers"), list):
        out["controllers"] = [
            {**c, "module": os.path.abspath(base / c["module"])}
            if isinstance(c, dict) and isinstance(c.get("module"), str) and c["module"].endswith(".py") else c
            for c in out["controllers"]]
    return out


def scenario_from_dict(data: Mapping[str, Any], *, base_dir: str | Path, path: str | Path | None = None) -> Scenario:
    """Validate scenario data (e.g. a sweep's variant), loading its files relative to ``base_dir``.

    ``path`` is only used in error messages and :attr:`Scenario.path`.
    """
    where = Path(path) if path is not None else None
    try:
        scenario = Scenario.model_validate(_with_controller_files(data, Path(base_dir)))
    except ValidationError as err:
        raise condense(where, err, Scenario) from None
    base = Path(base_dir)
    loaded: dict[str, Any] = {}
    fields = (("vehicle", load_vehicle), ("environment", load_environment),
              *((("plant_vehicle", load_vehicle),) if scenario.plant_vehicle is not None else ()))
    for field, loader in fields:
        file = base / getattr(scenario, field)
        try:
            loaded[field] = loader(file)
        except ConfigError as err:
            raise ConfigError(str(err), path=where, field=field) from None
        loaded[f"{field}_path"] = Path(os.path.abspath(file))
    check_against_files(scenario, loaded["vehicle"], loaded["environment"], where)
    plant = loaded.get("plant_vehicle")
    if plant is not None and plant.n_rotors != loaded["vehicle"].n_rotors:
        raise ConfigError(f"{plant.n_rotors} rotors, the declared vehicle has {loaded['vehicle'].n_rotors}",
                          path=where, field="plant_vehicle")
    for i, c in enumerate(scenario.controllers):
        if c.module.endswith(".py") and not Path(c.module).is_file():
            raise ConfigError(f"controller file {c.module!r} not found", path=where, field=f"controllers[{i}].module")
    scenario._path = where
    scenario._vehicle_path, scenario._environment_path = loaded["vehicle_path"], loaded["environment_path"]
    scenario._vehicle, scenario._environment = loaded["vehicle"], loaded["environment"]
    scenario._plant_vehicle, scenario._plant_vehicle_path = plant, loaded.get("plant_vehicle_path")
    return scenario


def load_scenario(path: str | Path) -> Scenario:
    """Load, validate and check a scenario file and the files it names; any problem raises ConfigError."""
    p = Path(path)
    document = load_toml(p, _Document)
    return scenario_from_dict(document.model_extra or {}, base_dir=p.parent, path=p)
