"""A plant reports its step's events through ``Plant.events``: the multirotor FMUs (FMI 2 and 3) raise none, and
a plant that asks to terminate ends the run after that tick."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cosim.config.effects import Effects
from cosim.config.environment import Environment
from cosim.config.fmu_parameters import plant_parameters
from cosim.config.vehicle import Vehicle
from cosim.fmu.build import fmi3_path
from cosim.plant.casadi_plant import CasadiPlant
from cosim.plant.fmi import FmiInstance
from cosim.plant.protocol import PlantEvent, PlantEventKind
from tests.master_helpers import run, scenario, ticks


@pytest.mark.parametrize("version", [2, 3])
def test_the_multirotor_fmus_raise_no_events(fmu_path: Path, fiberthex: Vehicle, small_room: Environment,
                                             version: int) -> None:
    params = plant_parameters(fiberthex, small_room, Effects.all_on(), initial_position=(0.5, 0.0, 0.3), seed=2)
    with FmiInstance(fmu_path if version == 2 else fmi3_path(fmu_path)) as plant:
        assert plant.fmi_version == version
        plant.configure(params)
        plant.initialize()
        hover = np.array(fiberthex.hover_forces())
        for _ in range(100):
            plant.step(hover, 0.004)
            assert plant.events() == []
        assert plant.time == pytest.approx(0.4)


def test_a_plant_that_asks_to_terminate_ends_the_run(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    calls = [0]

    def events(self: CasadiPlant) -> list[PlantEvent]:
        calls[0] += 1
        return [PlantEvent(PlantEventKind.TERMINATE, calls[0] * 0.004)] if calls[0] == 50 else []

    monkeypatch.setattr(CasadiPlant, "events", events)
    manifest, run_dir = run(scenario(duration=1.0), tmp_path, plant="casadi", fleet="inprocess")
    assert manifest["status"] == "completed"
    assert len(ticks(run_dir)) == 50 and calls[0] == 50  # 250 ticks without the event
