"""Invalid FMU parameters or inputs give an error status with a logged message, never a crash of the host."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from cosim.config.effects import Effects
from cosim.config.environment import Environment
from cosim.config.fmu_parameters import plant_parameters
from cosim.config.vehicle import Vehicle
from cosim.plant.fmi import FmiInstance
from cosim.plant.protocol import FmuError


def _params(vehicle: Vehicle) -> dict:
    return plant_parameters(vehicle, Environment(), Effects.all_on())


@pytest.mark.parametrize(("override", "message"), [
    ({"mass": -1.0}, "mass"),
    ({"mass": 0.0}, "mass"),
    ({"rotor[2].axis.z": 0.5}, "rotor[2].axis.x"),
    ({"rotor[1].axis.x": 0.0, "rotor[1].axis.y": 0.0, "rotor[1].axis.z": 0.0}, "unit vector"),
    ({"n_rotors": 9}, "n_rotors"),
    ({"n_rotors": 0}, "n_rotors"),
    ({"n_walls": 5}, "n_walls"),
    ({"n_walls": 1, "wall[1].normal.x": 0.3}, "wall normal"),
    ({"rotor[3].spin": 0.5}, "rotor[3].spin"),
    ({"inertia.xy": 1.0}, "positive definite"),
    ({"force_min": 13.0}, "force_min"),
    ({"rotor_radius": 0.0}, "rotor_radius"),
    ({"solver_step_max": 0.01}, "solver_step_max"),
    ({"rotor[2].efficiency": 3.0}, "rotor[2].efficiency"),
    ({"initial.qw": 0.0}, "quaternion"),
])
def test_invalid_parameter_is_an_error_status_with_message(
    fmu_path: Path, fiberthex: Vehicle, override: dict, message: str
) -> None:
    with FmiInstance(fmu_path) as fmu:
        fmu.configure(_params(fiberthex) | override)
        with pytest.raises(FmuError) as err:
            fmu.initialize()
    assert message in str(err.value)


def test_unused_rotor_slots_are_not_validated(fmu_path: Path, fiberthex: Vehicle) -> None:
    """Rotor 8 does not exist on a hexarotor, so its (default) values must not be range-checked."""
    with FmiInstance(fmu_path) as fmu:
        fmu.configure(_params(fiberthex) | {"rotor[8].axis.z": 0.0})
        fmu.initialize()


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_values_are_rejected_when_set(fmu_path: Path, fiberthex: Vehicle, bad: float) -> None:
    with FmiInstance(fmu_path) as fmu:
        with pytest.raises(FmuError) as err:
            fmu.configure({"mass": bad})
        assert "not finite" in str(err.value)
        fmu.configure(_params(fiberthex))
        fmu.initialize()
        with pytest.raises(FmuError) as err:
            fmu.step(np.array([4.5, 4.5, bad, 4.5, 4.5, 4.5]), 0.004)
        assert "f_cmd[3]" in str(err.value)


def test_fixed_parameter_cannot_change_mid_run_tunable_can(fmu_path: Path, fiberthex: Vehicle) -> None:
    with FmiInstance(fmu_path) as fmu:
        fmu.configure(_params(fiberthex))
        fmu.initialize()
        fmu.step(fiberthex.hover_forces(), 0.004)
        with pytest.raises(FmuError) as err:
            fmu.configure({"mass": 3.0})
        assert "fixed parameter" in str(err.value)
        fmu.configure({"rotor[3].force_offset": 2.6, "rotor[6].force_offset": 2.6})  # a scenario event
        fmu.step(fiberthex.hover_forces(), 0.004)
        assert fmu.get("force_offset.fz") == pytest.approx(2 * 2.6 * fiberthex.rotors[2].axis[2], rel=1e-12)


def test_invalid_tunable_value_mid_run_is_an_error(fmu_path: Path, fiberthex: Vehicle) -> None:
    with FmiInstance(fmu_path) as fmu:
        fmu.configure(_params(fiberthex))
        fmu.initialize()
        with pytest.raises(FmuError) as err:
            fmu.configure({"rotor[1].efficiency": -0.5})
        assert "rotor[1].efficiency" in str(err.value)


def test_diverging_state_is_an_error_not_nan_outputs(fmu_path: Path, fiberthex: Vehicle) -> None:
    params = plant_parameters(fiberthex, Environment(), Effects()) | {"initial.wx": 1e200}
    with FmiInstance(fmu_path) as fmu:
        fmu.configure(params)
        fmu.initialize()
        with pytest.raises(FmuError) as err:
            for _ in range(10):
                fmu.step(fiberthex.hover_forces(), 0.004)
        assert "non-finite" in str(err.value)


def test_unknown_variable_name_is_a_clear_error(fmu_path: Path) -> None:
    with FmiInstance(fmu_path) as fmu, pytest.raises(KeyError, match="no variable 'masss'"):
        fmu.configure({"masss": 1.0})
