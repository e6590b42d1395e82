"""The FMI 3.0 FMU: built beside the FMI 2.0 one from the same core, standard (FMPy validates, fmusim runs it),
hovers on its own defaults, exports only FMI 3 functions, and steps to the same outputs as the FMI 2.0 FMU."""

from __future__ import annotations

import csv
import subprocess
import tempfile
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.validation import validate_fmu

from cosim.config.effects import Effects
from cosim.config.environment import Environment
from cosim.config.fmu_parameters import plant_parameters
from cosim.config.vehicle import Vehicle
from cosim.fmu.build import fmi3_path, inputs_hash
from cosim.plant.fmi import FmiInstance
from cosim.plant.protocol import FmuError
from tests.test_fmu_defaults import FMUSIM, POSITION, _drift, _dynamic_symbols


@pytest.fixture(scope="session")
def fmu3_path(fmu_path: Path) -> Path:
    return fmi3_path(fmu_path)  # built with the FMI 2.0 FMU by the same cached build


def test_fmi3_validates_and_is_the_same_build(fmu_path: Path, fmu3_path: Path) -> None:
    assert validate_fmu(str(fmu3_path)) == []
    md = read_model_description(str(fmu3_path))
    assert md.fmiVersion == "3.0" and md.coSimulation is not None
    assert md.guid == read_model_description(str(fmu_path)).guid == "{" + _uuid(inputs_hash()) + "}"
    f_cmd = next(v for v in md.modelVariables if v.name == "f_cmd")
    assert f_cmd.causality == "input" and [d.start for d in f_cmd.dimensions] == [8]
    names = set(zipfile.ZipFile(fmu3_path).namelist())
    assert {"binaries/x86_64-linux/Multirotor.so", "documentation/index.html", "sources/fmi3_layer.c",
            "sources/buildDescription.xml"} <= names


def _uuid(digest: str) -> str:
    import uuid

    return str(uuid.UUID(digest[:32]))


def test_fmi3_exports_only_fmi3_functions(fmu3_path: Path) -> None:
    with tempfile.TemporaryDirectory() as tmp, zipfile.ZipFile(fmu3_path) as z:
        z.extract("binaries/x86_64-linux/Multirotor.so", tmp)
        symbols = _dynamic_symbols(Path(tmp) / "binaries/x86_64-linux/Multirotor.so")
    assert all(s.startswith("fmi3") for s in symbols), sorted(s for s in symbols if not s.startswith("fmi3"))
    assert len(symbols) == 75  # every function of fmi3Functions.h: importers bind them all


def test_fmi3_fmpy_hovers_with_no_start_values(fmu3_path: Path) -> None:
    result = simulate_fmu(str(fmu3_path), stop_time=5.0, output=POSITION)
    p = np.column_stack([result[n] for n in POSITION])
    assert result["time"][-1] == pytest.approx(5.0) and _drift(p) <= 1e-3


@pytest.mark.skipif(not FMUSIM.exists(), reason="Reference-FMUs fmusim not built")
def test_fmi3_fmusim_hovers_with_no_options(fmu3_path: Path) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "out.csv"
        subprocess.run([str(FMUSIM), "--stop-time", "5", "--output-file", str(out), str(fmu3_path)],
                       check=True, capture_output=True, timeout=60)
        with out.open() as f:
            rows = list(csv.DictReader(f))
    p = np.array([[float(r[n]) for n in POSITION] for r in rows])
    assert float(rows[-1]["time"]) == pytest.approx(5.0) and _drift(p) <= 1e-3


def test_fmi2_and_fmi3_step_to_the_same_outputs(fmu_path: Path, fmu3_path: Path, fiberthex: Vehicle,
                                                small_room: Environment) -> None:
    """Same parameters and inputs, every effect on, through FmiInstance (the master's stepping path)."""
    params = plant_parameters(fiberthex, small_room, Effects.all_on(), initial_position=(0.5, 0.3, 0.4), seed=7)
    rng = np.random.default_rng(3)
    with FmiInstance(fmu_path) as a, FmiInstance(fmu3_path) as b:
        assert (a.fmi_version, b.fmi_version) == (2, 3)
        for plant in (a, b):
            plant.configure(params)
            plant.initialize()
        worst = 0.0
        for k in range(300):
            cmd = fiberthex.hover_forces() + 0.3 * rng.standard_normal(6)
            wrench = 0.2 * rng.standard_normal(6)
            for plant in (a, b):
                plant.set_external_wrench(wrench)
                plant.step(cmd, 0.004)
            if k == 150:  # a scenario event: tunable parameters between steps
                for plant in (a, b):
                    plant.configure({"wall.enabled": False, "rotor[2].efficiency": 0.8})
            worst = max(worst, float(np.max(np.abs(a.outputs - b.outputs))))
        assert worst <= 1e-12
        assert abs(b.get("turbulence.fx")) > 1e-6 and abs(b.get("external.fx")) > 1e-6
        np.testing.assert_array_equal(b.get_real(["mass"]), [fiberthex.mass])


def test_fmi3_errors_are_statuses_with_messages(fmu3_path: Path, fiberthex: Vehicle) -> None:
    with FmiInstance(fmu3_path) as plant, pytest.raises(FmuError, match="mass"):
        plant.configure({"mass": -1.0})
        plant.initialize()
    with FmiInstance(fmu3_path) as plant:
        plant.configure(plant_parameters(fiberthex, Environment(), Effects()))
        plant.initialize()
        with pytest.raises(FmuError, match="fixed parameter"):
            plant.configure({"mass": 3.0})


def test_the_master_plant_steps_either_fmu(fmu_path: Path, fmu3_path: Path, fiberthex: Vehicle,
                                            small_room: Environment) -> None:
    """The kernel's FmiPlant, built from each model description and the packaged mapping, gives the same
    measured state, true state and recorded columns from the FMI 2.0 and the FMI 3.0 FMU."""
    from cosim.plant.fmi_plant import FmiPlant
    from cosim.plant.mapping import ModelVariables, load_mapping, mapping_path

    params = plant_parameters(fiberthex, small_room, Effects.all_on(), initial_position=(0.5, 0.3, 0.4), seed=2)
    plants = []
    for path in (fmu_path, fmu3_path):
        variables = ModelVariables.read(path)
        assert "f_cmd[1]" in variables.inputs
        plant = FmiPlant(path, variables, load_mapping(mapping_path(path, variables.model_name), variables, 6))
        plant.configure(params)
        plant.initialize()
        plants.append(plant)
    a, b = plants
    try:
        assert a.record_columns == b.record_columns
        rng = np.random.default_rng(5)
        for _ in range(200):
            cmd = fiberthex.hover_forces() + 0.2 * rng.standard_normal(6)
            a.step(cmd, 0.004)
            b.step(cmd, 0.004)
            for got, want in ((b.measured(), a.measured()), (b.true_state(), a.true_state()),
                              (b.record(), a.record())):
                np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
        assert abs(a.true_state()[2] - 0.4) > 1e-4  # it moved
    finally:
        a.close()
        b.close()
