"""Validated vehicle and environment files (DESIGN.md §3).

Everything a user writes by hand is parsed here, once, into frozen pydantic models; every malformed input
becomes a :class:`ConfigError` naming the file and the field, so no tool downstream has to re-check it.
"""

from cosim.config.environment import (
    MAX_WALLS,
    Ceiling,
    DeclaredEffect,
    EffectName,
    Environment,
    Floor,
    Surface,
    Wall,
    load_environment,
)
from cosim.config.errors import (
    ConfigError,
    config_errors_exit,
    exit_on_config_error,
    format_validation_error,
)
from cosim.config.loading import load_toml, repo_root
from cosim.config.vehicle import (
    MAX_ROTORS,
    STANDARD_GRAVITY,
    Rotor,
    Vehicle,
    default_vehicle_path,
    load_vehicle,
)

__all__ = [
    "MAX_ROTORS",
    "MAX_WALLS",
    "STANDARD_GRAVITY",
    "Ceiling",
    "ConfigError",
    "DeclaredEffect",
    "EffectName",
    "Environment",
    "Floor",
    "Rotor",
    "Surface",
    "Vehicle",
    "Wall",
    "config_errors_exit",
    "default_vehicle_path",
    "exit_on_config_error",
    "format_validation_error",
    "load_environment",
    "load_toml",
    "load_vehicle",
    "repo_root",
]
