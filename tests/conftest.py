"""Shared fixtures: the real compiled plant FMU (built once by `make fmu`, reused from its cache here)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from cosim.config.effects import Effects
from cosim.config.environment import Environment, load_environment
from cosim.config.vehicle import Vehicle, default_vehicle_path, load_vehicle
from cosim.fmu.build import ensure_fmu
from cosim.plant.fmi import FmiInstance

REPO = Path(__file__).resolve().parents[1]
ENVIRONMENTS = REPO / "scenarios" / "environments"


@pytest.fixture(scope="session")
def fmu_path() -> Path:
    path, _ = ensure_fmu()  # a no-op when `make fmu` has built it (cached by input hash)
    return path


@pytest.fixture(scope="session")
def fiberthex() -> Vehicle:
    return load_vehicle(default_vehicle_path())


@pytest.fixture(scope="session")
def crazyflie() -> Vehicle:
    return load_vehicle(REPO / "scenarios" / "vehicles" / "crazyflie21.toml")


@pytest.fixture(scope="session")
def small_room() -> Environment:
    return load_environment(ENVIRONMENTS / "small_room.toml")


@pytest.fixture
def plant(fmu_path: Path) -> Iterator[FmiInstance]:
    fmu = FmiInstance(fmu_path)
    yield fmu
    fmu.close()


def all_effects() -> Effects:
    return Effects.all_on()
