"""SSP parameter sets per shipped vehicle and environment, and one .ssp package per vehicle, read and
simulated by FMPy's own SSP support (fmpy.ssp)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from fmpy.ssp.simulation import simulate_ssp
from fmpy.ssp.ssd import ParameterSet, read_ssd, read_ssv

from cosim.config.environment import load_environment
from cosim.config.fmu_parameters import environment_parameters
from cosim.config.vehicle import load_vehicle
from cosim.fmu.ssp import COMPONENT, SCENARIOS, SSP_DIR, ensure_ssp

VEHICLES = sorted(p.stem for p in (SCENARIOS / "vehicles").glob("*.toml"))
ENVIRONMENTS = sorted(p.stem for p in (SCENARIOS / "environments").glob("*.toml"))


def _values(ssv: Path) -> dict[str, str]:
    parameter_set = read_ssv(str(ssv))  # validates against the SSP schema
    return {p.name.removeprefix(f"{COMPONENT}."): p.value for p in parameter_set.parameters}


@pytest.mark.parametrize("vehicle", VEHICLES)
def test_vehicle_parameter_set_is_the_toml_file(vehicle: str) -> None:
    v = load_vehicle(SCENARIOS / "vehicles" / f"{vehicle}.toml")
    values = _values(SSP_DIR / "vehicles" / f"{vehicle}.ssv")
    assert float(values["mass"]) == v.mass and int(values["n_rotors"]) == v.n_rotors
    for i, rotor in enumerate(v.rotors, start=1):
        assert [float(values[f"rotor[{i}].position.{c}"]) for c in "xyz"] == list(rotor.position)
    np.testing.assert_allclose([float(values[f"f_cmd[{i}]"]) for i in range(1, v.n_rotors + 1)],
                               v.hover_forces(), rtol=0, atol=1e-12)


@pytest.mark.parametrize("environment", ENVIRONMENTS)
def test_environment_parameter_set_is_the_toml_file(environment: str) -> None:
    env = load_environment(SCENARIOS / "environments" / f"{environment}.toml")
    values = _values(SSP_DIR / "environments" / f"{environment}.ssv")
    for name, value in environment_parameters(env).items():
        assert float(values[name]) == float(value), name
    assert "ceiling.z" in values and "floor.x_min" in values  # complete geometry, also when unbounded


def _hover_drift(result: np.ndarray) -> float:
    p = np.column_stack([result[f"{COMPONENT}.true_p{c}"] for c in "xyz"])
    return float(np.max(np.linalg.norm(p - p[0], axis=1)))


@pytest.mark.parametrize("vehicle", VEHICLES)
def test_vehicle_ssp_hovers_in_fmpy(fmu_path: Path, vehicle: str) -> None:
    ssp = ensure_ssp(vehicle, fmu_path)
    ssd = read_ssd(str(ssp))  # validates the SSD against the schema and reads the bound parameter set
    (binding,) = ssd.system.parameterBindings
    (parameter_set,) = binding.parameterValues
    assert {p.name for p in parameter_set.parameters} >= {f"{COMPONENT}.mass", f"{COMPONENT}.f_cmd[1]"}
    result = simulate_ssp(str(ssp), stop_time=5.0, step_size=0.004, parameter_set=parameter_set)
    assert result["time"][-1] >= 5.0 - 0.005
    assert result[f"{COMPONENT}.true_pz"][0] == pytest.approx(1.0, abs=1e-6)
    assert _hover_drift(result) <= 1e-3
    # The set was applied: rotor 1 holds this vehicle's hover force, not the FMU's default vehicle's.
    hover = load_vehicle(SCENARIOS / "vehicles" / f"{vehicle}.toml").hover_forces()[0]
    np.testing.assert_allclose(result[f"{COMPONENT}.gamma1"], hover, rtol=1e-9)


@pytest.mark.parametrize("environment", ["small_room", "platform_edge"])
def test_vehicle_in_an_environment_set(fmu_path: Path, environment: str) -> None:
    """The vehicle package with an environment set added: geometry only (effects off), still a hover."""
    ssp = ensure_ssp("fiberthex", fmu_path)
    vehicle = read_ssd(str(ssp)).system.parameterBindings[0].parameterValues[0]
    env = read_ssv(str(SSP_DIR / "environments" / f"{environment}.ssv"))
    merged = ParameterSet(name=f"fiberthex+{environment}")
    merged.parameters = list(vehicle.parameters) + list(env.parameters)
    result = simulate_ssp(str(ssp), stop_time=1.0, step_size=0.004, parameter_set=merged)
    assert _hover_drift(result) <= 1e-3
